"""Top-level URLs: admin, accounts, pages, API and checked media (nothing under MEDIA_ROOT is public)."""

from django.contrib import admin
from django.contrib.auth import views as auth_views
from django.urls import include, path

from frontend.views.checked_media import pm_clip_media, presented_media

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
    # Media: a presentation's signed URLs (annotators) and a clip's files (PMs); see frontend.views.checked_media.
    path("m/<str:token>", presented_media, name="presented-media"),
    path("projects/<int:pk>/clips/<int:clip_id>/<str:file>", pm_clip_media, name="pm-clip-media"),
    path("", include("frontend.urls")),
]
