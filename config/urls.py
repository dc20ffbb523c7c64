"""Top-level URLs: admin, accounts, pages, API and (outside production) media."""

from django.conf import settings
from django.contrib import admin
from django.contrib.auth import views as auth_views
from django.urls import include, path, re_path

from frontend.views.media import serve_media

#: API paths answer Django-level errors as JSON with the uniform body (annotation.core.http).
handler400 = "annotation.core.http.bad_request"
handler500 = "annotation.core.http.server_error"

admin.site.site_header = "Clipwise administration"
admin.site.site_title = "Clipwise admin"

urlpatterns = [
    path("admin/", admin.site.urls),
    path("accounts/login/", auth_views.LoginView.as_view(), name="login"),
    path("accounts/logout/", auth_views.LogoutView.as_view(), name="logout"),
    path("api/v1/", include("config.api_urls")),
    path("", include("frontend.urls")),
]

if settings.CLIPWISE_SERVE_MEDIA:
    urlpatterns.append(re_path(r"^media/(?P<path>.+)$", serve_media, name="media"))
