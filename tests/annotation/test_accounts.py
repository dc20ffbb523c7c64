"""Accounts: usernames that cannot pass for someone else, 12-character passwords, and sign-in lockout."""

import pytest
from django.contrib.auth import get_user_model
from django.test import Client

from annotation.access.invitations import annotator_sign_up, invitation_create
from annotation.access.usernames import username_normalize
from annotation.core.errors import ClipwiseError

from factories import make_project, make_user

GOOD_PASSWORD = "orange-kettle-sunrise"


@pytest.fixture
def invitation():
    return invitation_create(project=make_project())


REFUSED_USERNAMES = [
    ("j\u043ehn", "mixes Cyrillic and Latin"),  # Cyrillic o among Latin letters
    ("p\u03b1ypal", "mixes Greek and Latin"),
    ("admin\u202egnp", "bidirectional control"),
    ("ann\u200bie", "invisible or control"),
    ("ann\x07ie", "invisible or control"),
    ("bob\x00", "NUL"),
    ("<script>", "holds < >"),
    ("o'brien", "holds '"),
    ("tom&jerry", "holds &"),
    ('say"hi"', 'holds "'),
    ("a" * 151, "the limit is 150"),
    ("a" * 500, "500 characters long"),
    ("two words", "no spaces"),
    ("   ", "Choose a username"),
]


@pytest.mark.parametrize(("username", "problem"), REFUSED_USERNAMES)
def test_usernames_that_could_pass_for_someone_else_are_refused(username, problem):
    with pytest.raises(ClipwiseError, match=problem) as caught:
        username_normalize(username)
    assert caught.value.field == "username"


@pytest.mark.parametrize(
    ("typed", "stored"),
    [("\uff4a\uff4f\uff48\uff4e", "john"), ("  maria.k  ", "maria.k"), ("\u65e5\u672ctaro", "\u65e5\u672ctaro"),
     ("\u0418\u0432\u0430\u043d", "\u0418\u0432\u0430\u043d"), ("Ünal_ö", "Ünal_ö")],
)  # fmt: skip
def test_usernames_are_stored_nfkc_normalised(typed, stored):
    assert username_normalize(typed) == stored


@pytest.mark.django_db
@pytest.mark.parametrize(("username", "problem"), REFUSED_USERNAMES)
def test_the_join_page_refuses_those_usernames_and_creates_no_account(invitation, username, problem):
    body = {"username": username, "password": GOOD_PASSWORD, "password2": GOOD_PASSWORD}
    response = Client().post(f"/join/{invitation.token}/", body)
    assert response.status_code == 200
    assert problem.split()[-1] in response.content.decode().replace("&lt;", "<").replace("&#x27;", "'").replace(
        "&quot;", '"'
    ).replace("&amp;", "&")
    assert not get_user_model().objects.exists()


@pytest.mark.django_db
def test_a_full_width_twin_of_a_taken_name_is_taken(invitation):
    make_user("john")
    with pytest.raises(ClipwiseError, match="taken"):
        annotator_sign_up(token=invitation.token, username="\uff2a\uff4f\uff48\uff4e", password=GOOD_PASSWORD)


@pytest.mark.django_db
@pytest.mark.parametrize(
    ("password", "problem"),
    [
        ("short-pass1", "at least 12 characters"),
        ("password1234", "too common"),
        ("839274619283", "entirely numeric"),
        ("carolinesmith", "too similar to the username"),
    ],
)
def test_sign_up_passwords_pass_djangos_validators(invitation, password, problem):
    with pytest.raises(ClipwiseError, match=problem) as caught:
        annotator_sign_up(token=invitation.token, username="carolinesmith", password=password)
    assert caught.value.field == "password"
    assert not get_user_model().objects.exists()


@pytest.mark.django_db
def test_the_admin_refuses_a_mixed_script_username():
    client = Client()
    client.force_login(make_user("root", is_staff=True, is_superuser=True))
    body = {"username": "j\u043ehn", "password1": GOOD_PASSWORD, "password2": GOOD_PASSWORD, "usable_password": "true"}
    response = client.post("/admin/auth/user/add/", body)
    assert response.status_code == 200
    assert "mixes Cyrillic and Latin" in response.content.decode()
    assert not get_user_model().objects.filter(username="j\u043ehn").exists()
    response = client.post("/admin/auth/user/add/", {**body, "username": "\uff4a\uff4f\uff48\uff4e"})
    assert response.status_code == 302
    assert get_user_model().objects.filter(username="john").exists()


def _sign_in(client, username, password, url="/accounts/login/"):
    return client.post(url, {"username": username, "password": password})


@pytest.mark.django_db
def test_ten_wrong_passwords_lock_the_username_from_that_address_for_15_minutes():
    make_user("victim", password=GOOD_PASSWORD)
    make_user("bystander", password=GOOD_PASSWORD)
    attacker = Client(REMOTE_ADDR="203.0.113.7")
    for _ in range(9):
        assert _sign_in(attacker, "victim", "guess-guess-guess").status_code == 200
    locked = _sign_in(attacker, "victim", "guess-guess-guess")
    assert locked.status_code == 429
    assert "try again then" in locked.content.decode() and "in 15 minutes" in locked.content.decode()
    assert int(locked["Retry-After"]) == 15 * 60
    # The right password does not get in during the lockout, on the site's login nor the admin's.
    assert _sign_in(attacker, "victim", GOOD_PASSWORD).status_code == 429
    assert _sign_in(attacker, "victim", GOOD_PASSWORD, url="/admin/login/").status_code == 429
    assert "_auth_user_id" not in attacker.session
    # Another username from that address, and the same username from elsewhere, still sign in.
    assert _sign_in(attacker, "bystander", GOOD_PASSWORD).status_code == 302
    assert _sign_in(Client(REMOTE_ADDR="198.51.100.2"), "victim", GOOD_PASSWORD).status_code == 302


@pytest.mark.django_db
def test_the_lockout_ends_after_the_cool_off(settings):
    from datetime import timedelta

    from axes.models import AccessAttempt

    make_user("victim", password=GOOD_PASSWORD)
    client = Client(REMOTE_ADDR="203.0.113.8")
    for _ in range(10):
        _sign_in(client, "victim", "guess-guess-guess")
    assert _sign_in(client, "victim", GOOD_PASSWORD).status_code == 429
    AccessAttempt.objects.update(attempt_time=AccessAttempt.objects.get().attempt_time - timedelta(minutes=16))
    assert _sign_in(client, "victim", GOOD_PASSWORD).status_code == 302


@pytest.mark.django_db
def test_a_success_clears_the_failure_count():
    make_user("forgetful", password=GOOD_PASSWORD)
    client = Client(REMOTE_ADDR="203.0.113.9")
    for _ in range(9):
        _sign_in(client, "forgetful", "guess-guess-guess")
    assert _sign_in(client, "forgetful", GOOD_PASSWORD).status_code == 302
    client.logout()
    for _ in range(9):
        assert _sign_in(client, "forgetful", "guess-guess-guess").status_code == 200
    assert _sign_in(client, "forgetful", GOOD_PASSWORD).status_code == 302


@pytest.mark.django_db
def test_behind_the_proxy_the_lockout_keys_on_nginxs_hop_not_what_the_client_claims(settings):
    settings.CLIPWISE_BEHIND_PROXY = True
    make_user("victim", password=GOOD_PASSWORD)
    for i in range(10):  # the attacker makes up a new first hop each time; nginx appends the real one
        client = Client(REMOTE_ADDR="10.0.0.2", HTTP_X_FORWARDED_FOR=f"192.0.2.{i}, 203.0.113.50")
        last = _sign_in(client, "victim", "guess-guess-guess")
    assert last.status_code == 429
