"""A self-contained HTML report: figures (PNGs beside it, each linked to its full-size image) and tables.

Figures are shown at their natural size up to the full width of the page (multi-panel figures
need it to stay legible; nothing is squeezed into a column) and link to the full-resolution
file; tables have a header row when a section gives ``columns``. The file is written atomically.
"""

from __future__ import annotations

import html
from pathlib import Path

from .io import atomic_write_text

__all__ = ["write_report"]

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.2em; margin-top: 1.8em; }
figure { display: block; margin: 1em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; } figcaption { font-size: 0.9em; color: #555; }
table { border-collapse: collapse; margin: 0.5em 0; } td, th { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f3f3f3; text-align: left; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
"""


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return html.escape(str(value))


def write_report(path: Path, title: str, sections: list[dict]) -> Path:
    """Write an HTML report.

    Parameters
    ----------
    path : Path
        Output file; figures are referenced relative to its folder.
    title : str
    sections : list of dict
        Each with ``heading``, optional ``text``, optional ``figures`` (list of
        ``(file name, caption)``), optional ``table`` (list of rows: ``(label, value, ...)``)
        and optional ``columns`` (the table's header cells).
    """
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>",
    ]
    for sec in sections:
        parts.append(f"<h2>{html.escape(sec['heading'])}</h2>")
        if sec.get("text"):
            parts.append(f"<p>{html.escape(sec['text'])}</p>")
        if sec.get("table"):
            head = ""
            if sec.get("columns"):
                head = "<tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in sec["columns"]) + "</tr>"
            body = "".join(
                f"<tr><th>{html.escape(str(row[0]))}</th>" + "".join(f"<td class='num'>{_fmt(v)}</td>" for v in row[1:]) + "</tr>"
                for row in sec["table"]
            )
            parts.append(f"<table>{head}{body}</table>")
        for name, caption in sec.get("figures", []):
            name, caption = html.escape(name), html.escape(caption)
            parts.append(
                f"<figure><a href='{name}'><img src='{name}' alt='{caption}'></a>"
                f"<figcaption>{caption} <a href='{name}'>(full size)</a></figcaption></figure>"
            )
    parts.append("</body></html>")
    return atomic_write_text(path, "\n".join(parts))
