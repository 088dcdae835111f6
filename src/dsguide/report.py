"""A self-contained HTML report: figures (linked PNGs beside it) and tables of numbers."""

from __future__ import annotations

import html
from pathlib import Path

__all__ = ["write_report"]

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1000px; margin: 2em auto; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.2em; margin-top: 1.8em; }
figure { display: inline-block; margin: 0.5em; width: 46%; vertical-align: top; }
figure img { width: 100%; border: 1px solid #ddd; } figcaption { font-size: 0.9em; color: #555; }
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
        ``(file name, caption)``) and optional ``table`` (list of ``(label, value)``).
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
            rows = "".join(f"<tr><th>{html.escape(k)}</th><td class='num'>{_fmt(v)}</td></tr>" for k, v in sec["table"])
            parts.append(f"<table>{rows}</table>")
        for name, caption in sec.get("figures", []):
            name, caption = html.escape(name), html.escape(caption)
            parts.append(f"<figure><img src='{name}' alt='{caption}'><figcaption>{caption}</figcaption></figure>")
    parts.append("</body></html>")
    path = Path(path)
    path.write_text("\n".join(parts))
    return path
