"""The qualification pages' data: the API URLs the test page uses, and answers as the annotator saw them.

The test page holds no item: its script asks the server for each one in turn (qualification.apis).
"""

from django.urls import reverse

from qualification.models import QualificationAttempt

_TOKEN_PLACEHOLDER = "00000000-0000-0000-0000-000000000000"


def next_item_url(*, attempt: QualificationAttempt) -> str:
    """The URL the test page asks for its next item."""
    return reverse("api-qualification-next", args=[attempt.pk])


def answered_count(*, attempt: QualificationAttempt) -> int:
    """How many of the attempt's items are answered (to resume from the right item)."""
    return attempt.items.exclude(choice="").count()


def answer_url_template() -> str:
    """The item-answer API's URL with ``{token}`` where the page's script puts an item's token."""
    return reverse("api-qualification-answer", args=[_TOKEN_PLACEHOLDER]).replace(_TOKEN_PLACEHOLDER, "{token}")


def screen_label(choice: str, *, left_is_a: bool) -> str:
    """A segment-terms answer as the annotator saw it on screen."""
    if choice in ("a", "b"):
        return "left clip better" if (choice == "a") == left_is_a else "right clip better"
    return {"equal": "about equal", "cant_tell": "can't tell"}.get(choice, choice)


def qualification_wrong_items(*, attempt: QualificationAttempt) -> list:
    """The attempt's wrong items, each with the answer given and the right one in on-screen terms."""
    wrong = list(attempt.items.filter(correct=False).select_related("gold"))
    for item in wrong:  # the annotator saw left and right, not A and B
        item.answered_label = screen_label(item.choice, left_is_a=item.left_is_a)
        item.correct_label = screen_label(item.gold.correct, left_is_a=item.left_is_a)
    return wrong


def qualification_needed(*, attempt: QualificationAttempt) -> int:
    """How many right answers pass the attempt."""
    return int(attempt.project.qualification_pass_mark * attempt.total) + 1
