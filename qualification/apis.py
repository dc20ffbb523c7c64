"""REST endpoint of the qualification test: answer one item (scoring happens on submit, server-side)."""

from drf_spectacular.utils import extend_schema
from rest_framework import serializers
from rest_framework.permissions import IsAuthenticated
from rest_framework.response import Response
from rest_framework.views import APIView

from annotation.core.http import error_responses, uniform_exception_handler
from annotation.labeling.rules import SCREEN_CHOICES
from qualification.services import item_answer


class ItemAnswerApi(APIView):
    """Record the answer to one test item, in screen terms; it can change until the attempt is submitted."""

    permission_classes = [IsAuthenticated]

    def get_exception_handler(self):
        """Errors as every API's: {"detail", "code", "field"}, validation errors included."""
        return uniform_exception_handler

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
                400, 403, 409, e403="This test item is not yours.", e409="The attempt is submitted; answers are final."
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
