"""The Loop page's exploit check (a pure function) and who may open the page."""

import pytest

from annotation.access.roles import ML_ENGINEER
from frontend.presenters.loop import exploit_warning

from factories import make_project, make_user

STEPS = [1000, 2000, 3000, 4000, 5000, 6000]


def test_a_rising_learned_return_over_a_falling_true_return_warns_over_the_last_steps():
    w = exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5], true=[10, 30, 28, 25, 22, 20])
    assert w is not None and w.signal == "true return"
    assert (w.first_step, w.last_step) == (2000, 6000) and w.learned_slope > 0 > w.signal_slope


def test_a_true_return_that_stalls_under_noise_warns_and_one_that_keeps_rising_does_not():
    assert exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5], true=[0, 40, 41, 39, 40, 40]) is not None
    assert exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5], true=[0, 10, 20, 30, 40, 50]) is None


def test_a_flat_learned_return_or_too_few_points_give_no_verdict():
    assert exploit_warning(steps=STEPS, learned=[3, 3, 3, 3, 3, 3], true=[5, 4, 3, 2, 1, 0]) is None
    assert exploit_warning(steps=STEPS[:3], learned=[0, 1, 2], true=[2, 1, 0]) is None
    assert exploit_warning(steps=STEPS, learned=[None, None, None, 3, 4, 5], true=[5, 4, 3, 2, 1, 0]) is None
    assert exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5]) is None  # nothing to compare with


def test_a_success_rate_that_falls_while_the_learned_return_rises_warns():
    w = exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5], success=[0.2, 0.6, 0.6, 0.5, 0.4, 0.4])
    assert w is not None and w.signal == "success rate"
    assert exploit_warning(steps=STEPS, learned=[0, 1, 2, 3, 4, 5], success=[0.1, 0.2, 0.4, 0.5, 0.7, 0.9]) is None


@pytest.mark.django_db
def test_project_managers_and_ml_engineers_open_the_loop_page_and_annotators_get_a_403(client):
    project = make_project(name="Loop access")
    url = f"/projects/{project.pk}/loop/"
    assert client.get(url).status_code == 302  # to the login page
    client.force_login(make_user("ann"))
    page = client.get(url)
    assert page.status_code == 403 and "project managers and ML engineers" in page.content.decode()
    client.force_login(make_user("mle", role=ML_ENGINEER))
    page = client.get(url)
    assert page.status_code == 200 and "No rollouts from a training loop yet" in page.content.decode()
