"""Who may call the ML API: token authentication, role and scope permissions, per-token throttling."""

from django.conf import settings
from drf_spectacular.extensions import OpenApiAuthenticationExtension
from rest_framework import authentication, exceptions, permissions, throttling

from annotation.access.fail_open import FailOpenCache
from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER, user_has_role
from annotation.access.tokens import token_authenticate
from annotation.models import ApiToken

#: Roles that may use the ML API (by session or by token).
ML_API_ROLES = (PROJECT_MANAGER, ML_ENGINEER)


def user_may_use_ml_api(user) -> bool:
    """A project manager (or superuser) or an ML engineer."""
    return any(user_has_role(user, role) for role in ML_API_ROLES)


class TokenAuthentication(authentication.BaseAuthentication):
    """`Authorization: Token <secret>` or `Bearer <secret>`; refuses tokens of users outside the ML/PM roles."""

    keywords = ("token", "bearer")

    def authenticate(self, request):
        header = authentication.get_authorization_header(request).split()
        if not header or header[0].lower().decode(errors="replace") not in self.keywords:
            return None
        if len(header) != 2:
            raise exceptions.AuthenticationFailed(
                "Send the header as `Authorization: Token <secret>`, with no spaces in the secret."
            )
        try:
            secret = header[1].decode()
        except UnicodeDecodeError:
            raise exceptions.AuthenticationFailed("The token contains characters that are not ASCII.")
        token = token_authenticate(secret=secret)
        if token is None:
            raise exceptions.AuthenticationFailed(
                "Unknown, revoked or expired token. Create a new one on the API tokens page."
            )
        if not user_may_use_ml_api(token.user):
            raise exceptions.PermissionDenied(
                "This token's account is neither a project manager nor an ML engineer, so it may not use the ML API."
            )
        return token.user, token

    def authenticate_header(self, request) -> str:
        return 'Token realm="api"'


class TokenAuthenticationScheme(OpenApiAuthenticationExtension):
    """The token scheme in the OpenAPI schema."""

    target_class = "annotation.access.drf.TokenAuthentication"
    name = "tokenAuth"

    def get_security_definition(self, auto_schema):
        return {
            "type": "apiKey",
            "in": "header",
            "name": "Authorization",
            "description": "`Token <secret>` (or `Bearer <secret>`), from the API tokens page (/account/api-tokens/).",
        }


class _MlApiPermission(permissions.BasePermission):
    scope = ApiToken.Scope.READ

    def has_permission(self, request, view) -> bool:
        user = request.user
        if not (user and user.is_authenticated):
            raise exceptions.NotAuthenticated("Send an API token: `Authorization: Token <secret>`.")
        if not user_may_use_ml_api(user):
            raise exceptions.PermissionDenied("Only project managers and ML engineers may use the ML API.")
        token = request.auth
        if isinstance(token, ApiToken) and self.scope not in token.scopes:
            raise exceptions.PermissionDenied(f"This token lacks the '{self.scope}' scope; create one that has it.")
        return True


class MlRead(_MlApiPermission):
    """A project manager or ML engineer; a token needs the read scope."""

    scope = ApiToken.Scope.READ


class MlWrite(_MlApiPermission):
    """A project manager or ML engineer; a token needs the write scope."""

    scope = ApiToken.Scope.WRITE


class PmWrite(MlWrite):
    """A project manager (or superuser); a token needs the write scope. For a project's own settings."""

    def has_permission(self, request, view) -> bool:
        super().has_permission(request, view)
        if not user_has_role(request.user, PROJECT_MANAGER):
            raise exceptions.PermissionDenied("Only project managers may change a project's settings.")
        return True


class SchemaReader(permissions.BasePermission):
    """Who may read the OpenAPI schema and its reference pages: staff, project managers, ML engineers."""

    def has_permission(self, request, view) -> bool:
        user = request.user
        if not (user and user.is_authenticated):
            raise exceptions.NotAuthenticated("Sign in, or send an API token: `Authorization: Token <secret>`.")
        if not (user.is_staff or user_may_use_ml_api(user)):
            raise exceptions.PermissionDenied("The API reference is for project managers and ML engineers.")
        return True


class TokenRateThrottle(throttling.SimpleRateThrottle):
    """Requests per token (per user for session callers), rate from settings.CLIPWISE_API_TOKEN_RATE.

    The counts live in the cache (Redis), which fails open: while it cannot be reached, requests are
    not throttled (one log line per outage window) rather than refused.
    """

    scope = "ml_api"
    cache = FailOpenCache("default", what="API requests (not throttled meanwhile)")

    def get_rate(self) -> str:
        return settings.CLIPWISE_API_TOKEN_RATE

    def get_cache_key(self, request, view) -> str | None:
        if isinstance(request.auth, ApiToken):
            ident = f"token-{request.auth.pk}"
        elif request.user and request.user.is_authenticated:
            ident = f"user-{request.user.pk}"
        else:
            ident = f"anon-{self.get_ident(request)}"
        return self.cache_format % {"scope": self.scope, "ident": ident}
