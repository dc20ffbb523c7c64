"""REST API v1: annotation work, qualification, and the OpenAPI schema."""

from django.urls import path
from drf_spectacular.views import SpectacularAPIView

from annotation.apis import JudgementSubmitApi, PairNextApi
from qualification.apis import ItemAnswerApi

urlpatterns = [
    path("projects/<int:project_id>/next-pair", PairNextApi.as_view(), name="api-pair-next"),
    path("judgements", JudgementSubmitApi.as_view(), name="api-judgement-submit"),
    path("qualification/items/<uuid:token>/answer", ItemAnswerApi.as_view(), name="api-qualification-answer"),
    path("schema", SpectacularAPIView.as_view(), name="api-schema"),
]
