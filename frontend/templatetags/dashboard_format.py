"""Template filters of the dashboard: shares, numbers and money that show a dash when there is no value."""

from decimal import Decimal

from django import template
from django.utils import timezone
from django.utils.timesince import timesince

register = template.Library()

DASH = "—"


@register.filter
def pct(value, digits: int = 0) -> str:
    """0.914 -> "91%" (or with digits decimals); None -> a dash."""
    if value is None:
        return DASH
    return f"{float(value) * 100:.{int(digits)}f}%"


@register.filter
def num(value, digits: int = 0) -> str:
    """A number with thousands separators and the given decimals; None -> a dash."""
    if value is None:
        return DASH
    return f"{float(value):,.{int(digits)}f}"


@register.filter
def signed(value, digits: int = 2) -> str:
    """+0.031 / −0.120; None -> a dash."""
    if value is None:
        return DASH
    text = f"{abs(float(value)):.{int(digits)}f}"
    return ("+" if value >= 0 else "−") + text


@register.filter
def money(value) -> str:
    """A Decimal amount with two decimals and thousands separators."""
    if value is None:
        return DASH
    return f"{Decimal(value):,.2f}"


@register.filter
def width(value) -> str:
    """A 0..1 share as a CSS width percentage, clamped."""
    if value is None:
        return "0"
    return f"{max(0.0, min(1.0, float(value))) * 100:.1f}"


@register.filter
def age(value) -> str:
    """How long ago a time was: "just now" under a minute, else "3 minutes ago", "2 hours, 5 minutes ago"."""
    if value is None:
        return DASH
    if (timezone.now() - value).total_seconds() < 60:
        return "just now"
    return f"{timesince(value)} ago"
