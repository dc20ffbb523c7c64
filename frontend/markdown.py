"""Project instructions: markdown rendered to sanitised HTML."""

import markdown as md
import nh3

ALLOWED_TAGS = {
    "p",
    "ul",
    "ol",
    "li",
    "strong",
    "em",
    "code",
    "pre",
    "a",
    "h2",
    "h3",
    "h4",
    "blockquote",
    "br",
    "hr",
    "kbd",
}


def render_instructions(text: str) -> str:
    """Markdown to HTML with only harmless tags kept (PMs write it, annotators read it)."""
    html = md.markdown(text or "", extensions=["sane_lists"])
    return nh3.clean(html, tags=ALLOWED_TAGS, attributes={"a": {"href", "title"}})
