"""annotation's models, one module per sub-domain; every model is importable from here (app label "annotation")."""

from annotation.models.access import ApiToken
from annotation.models.labeling import (
    AppendOnlyError,
    Assignment,
    Choice,
    Judgement,
    JudgementVoid,
    Pair,
    Preference,
    Slot,
)
from annotation.models.media import Clip, RenderTurn, Segment, Trajectory
from annotation.models.outputs import DatasetExport, ExportCounter, QualitySnapshot
from annotation.models.projects import AggregationMethod, Invitation, Membership, Project

__all__ = [
    "AggregationMethod",
    "AppendOnlyError",
    "ApiToken",
    "Assignment",
    "Choice",
    "Clip",
    "DatasetExport",
    "ExportCounter",
    "Invitation",
    "Judgement",
    "JudgementVoid",
    "Membership",
    "Pair",
    "Preference",
    "Project",
    "QualitySnapshot",
    "RenderTurn",
    "Segment",
    "Slot",
    "Trajectory",
]
