"""Helpers for browser tests."""


def login(page, live_server, username: str, password: str) -> None:
    """Log in through the real login form and wait for the page after it."""
    page.goto(f"{live_server.url}/accounts/login/")
    page.fill("input[name=username]", username)
    page.fill("input[name=password]", password)
    with page.expect_navigation():
        page.click("button[type=submit]")


def project_with_rendered_pairs(name: str, n_pairs: int, **fields):
    """A project with a gait and a random rollout, their 4 clips rendered by the worker, and n_pairs pairs."""
    import numpy as np

    from annotation.labeling.pairs import pairs_sample
    from annotation.media.trajectories import trajectory_rollout
    from annotation.models import Clip

    from factories import make_project, wait_until

    project = make_project(name=name, **fields)
    trajectory_rollout(project=project, policy="gait", steps=60, seed=0)
    trajectory_rollout(project=project, policy="random", steps=60, seed=1)
    wait_until(
        lambda: Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 4,
        timeout=180,
        what="4 clips rendered",
    )
    pairs_sample(project=project, n=n_pairs, rng=np.random.default_rng(0))
    return project
