"""Only superusers manage users and permissions: a project manager cannot reach them through the admin."""

import pytest
from django.contrib.auth.models import Group, Permission

from annotation.access.roles import ML_ENGINEER, PROJECT_MANAGER, roles_ensure

from factories import make_user


@pytest.fixture
def pm_client(client):
    roles_ensure()
    pm = make_user("pm", role=PROJECT_MANAGER, is_staff=True)
    client.force_login(pm)
    return client, pm


@pytest.mark.django_db
def test_a_pm_cannot_open_the_admin_user_pages(pm_client):
    client, pm = pm_client
    other = make_user("ann")
    assert client.get("/admin/auth/user/").status_code == 403
    assert client.get(f"/admin/auth/user/{pm.pk}/change/").status_code == 403
    assert client.get(f"/admin/auth/user/{other.pk}/password/").status_code == 403
    assert client.get("/admin/auth/user/add/").status_code == 403
    assert client.get("/admin/auth/group/").status_code == 403


@pytest.mark.django_db
def test_a_pm_cannot_make_themselves_superuser(pm_client):
    client, pm = pm_client
    response = client.post(
        f"/admin/auth/user/{pm.pk}/change/",
        {"username": "pm", "is_active": "on", "is_staff": "on", "is_superuser": "on"},
    )
    assert response.status_code == 403
    pm.refresh_from_db()
    assert not pm.is_superuser


@pytest.mark.django_db
def test_a_pm_still_manages_projects_in_the_admin(pm_client):
    client, _ = pm_client
    assert client.get("/admin/annotation/project/").status_code == 200


@pytest.mark.django_db
def test_user_permissions_granted_to_a_role_by_hand_are_taken_back_on_migrate():
    roles_ensure()
    pm = Group.objects.get(name=PROJECT_MANAGER)
    pm.permissions.add(*Permission.objects.filter(content_type__app_label="auth"))
    roles_ensure()
    for role in (PROJECT_MANAGER, ML_ENGINEER):
        held = Group.objects.get(name=role).permissions.filter(content_type__app_label="auth")
        assert not held.exists(), f"{role} holds {[p.codename for p in held]}"
