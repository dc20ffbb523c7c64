"""REST endpoints of the qualification test: get the next item (one at a time), answer it (scored on submit)."""

from datetime import timedelta

from django.shortcuts import get_object_or_404
from drf_spectacular.utils import extend_schema
from rest_framework import serializers
from rest_framework.permissions import IsAuthenticated
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.core.http import error_responses, uniform_exception_handler
from annotation.labeling.rules import SCREEN_CHOICES
from annotation.media.presentations import ITEM, presentation_urls
from qualification.models import QualificationAttempt, QualificationItem
from qualification.services import item_answer, item_next

#: How long a served item's clip URLs stay valid at most (they also close when it is answered).
ITEM_MEDIA_TTL = timedelta(hours=2)


class QualificationApi(APIView):
    """A test taker's endpoint: signed in (session), errors as {"detail", "code", "field"}."""

    permission_classes = [IsAuthenticated]

    def get_exception_handler(self):
        """Errors as every API's: {"detail", "code", "field"}, validation errors included."""
        return uniform_exception_handler


class ItemMediaSerializer(serializers.Serializer):
    """Media URLs of one side of an item: opaque, for this item and this annotator only, until it is answered."""

    video = serializers.CharField()
    poster = serializers.CharField()


class ItemSerializer(serializers.Serializer):
    """One test item as the player shows it: no answer, no gold id, no clip name."""

    token = serializers.UUIDField()
    position = serializers.IntegerField()
    left = ItemMediaSerializer()
    right = ItemMediaSerializer()
    fps = serializers.IntegerField()
    duration_s = serializers.FloatField()


def item_data(*, item: QualificationItem, user) -> dict:
    """A served item for the page: its position, screen sides' media URLs and timing; nothing else."""
    clip = item.gold.pair.segment_a.clip
    media = presentation_urls(kind=ITEM, holder=item.token, user_id=user.pk, expires_at=item.served_at + ITEM_MEDIA_TTL)
    return {
        "token": str(item.token),
        "position": item.position,
        "left": media["left"],
        "right": media["right"],
        "fps": clip.fps,
        "duration_s": clip.duration_s,
    }


class ItemNextApi(QualificationApi):
    """The attempt's item to show now (served one at a time, each after the previous answer), or done."""

    class OutputSerializer(serializers.Serializer):
        done = serializers.BooleanField(help_text="Every item is answered: submit the test.")
        answered = serializers.IntegerField()
        total = serializers.IntegerField()
        item = ItemSerializer(allow_null=True)

    @extend_schema(
        request=None,
        responses={
            200: OutputSerializer,
            **error_responses(
                403, 404, 409, e403="This attempt is not yours.", e409="The attempt is submitted; see the result."
            ),
        },
        tags=["qualification"],
    )
    def post(self, request, attempt_id: int):
        attempt = get_object_or_404(QualificationAttempt, pk=attempt_id, annotator_id=request.user.pk)
        served = item_next(annotator=request.user, attempt=attempt)
        item = None
        if served.item is not None:
            full = QualificationItem.objects.select_related("gold__pair__segment_a__clip").get(pk=served.item.pk)
            item = item_data(item=full, user=request.user)
        return Response({"done": served.done, "answered": served.answered, "total": served.total, "item": item})


class ItemAnswerApi(QualificationApi):
    """Record the answer to the item on screen, in screen terms; answers are final, scoring happens on submit."""

    class InputSerializer(serializers.Serializer):
        choice = serializers.ChoiceField(choices=SCREEN_CHOICES)
        decision_ms = serializers.IntegerField(min_value=0, required=False, allow_null=True)

    class OutputSerializer(serializers.Serializer):
        answered = serializers.IntegerField()
        total = serializers.IntegerField()

    @extend_schema(
        request=InputSerializer,
        responses={
            200: OutputSerializer,
            **error_responses(
                400,
                403,
                409,
                e403="This test item is not yours.",
                e409="The item is not shown yet or answered already, or the attempt is submitted.",
            ),
        },
        tags=["qualification"],
    )
    def post(self, request, token):
        data = self.InputSerializer(data=request.data)
        data.is_valid(raise_exception=True)
        item = item_answer(
            annotator=request.user,
            item_token=token,
            choice=data.validated_data["choice"],
            decision_ms=data.validated_data.get("decision_ms"),
        )
        attempt = item.attempt
        answered = attempt.items.exclude(choice="").count()
        return Response({"answered": answered, "total": attempt.total})
