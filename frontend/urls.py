"""URLs of the server-rendered pages."""

from django.urls import path

from frontend import views

urlpatterns = [
    path("", views.home, name="home"),
    path("join/<str:token>/", views.join, name="join"),
    path("projects/<int:pk>/", views.project_detail, name="project-detail"),
    path("projects/<int:pk>/progress.json", views.project_progress, name="project-progress"),
    path("projects/<int:pk>/work/", views.work, name="work"),
    path("projects/<int:pk>/label/", views.label, name="label"),
    path("projects/<int:pk>/qualification/", views.qualification_start, name="qualification-start"),
    path("projects/<int:pk>/qualification/<int:attempt_id>/", views.qualification_take, name="qualification-take"),
    path("projects/<int:pk>/qualification/<int:attempt_id>/submit", views.qualification_submit, name="qualification-submit"),
    path("projects/<int:pk>/qualification/<int:attempt_id>/result", views.qualification_result, name="qualification-result"),
]
