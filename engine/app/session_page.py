"""The session page of ``swarmcap batch``: ``DIR/report.html``, one row per trial linking its report."""
from __future__ import annotations

import html
import time
from pathlib import Path

from .report import CSS


def _num(v, fmt: str) -> str:
    return "" if v is None or v == "" else format(float(v), fmt)


def session_html(rows: list[dict], out: Path, session: Path) -> str:
    """HTML of the session: status, frames, fitness, ms per frame, wall time, worker, error per trial;
    trial names link ``<trial>/report.html`` where it exists (paths relative to ``out``)."""
    done = sum(r["status"] == "done" for r in rows)
    head = ("<tr>" + "".join(f"<th>{h}</th>" for h in ("trial", "status", "frames", "mean fitness", "ms per frame",
                                                        "wall [s]", "worker", "warnings", "error")) + "</tr>")
    body = []
    for r in sorted(rows, key=lambda r: r["trial"]):
        name = html.escape(r["trial"])
        if (out / r["trial"] / "report.html").exists():
            name = f'<a href="{html.escape(r["trial"])}/report.html">{name}</a>'
        cls = "ok" if r["status"] == "done" else "bad"
        status = r["status"] + (" (kept)" if r.get("run") == "kept" else "")
        warnings = r.get("warnings") or []
        cells = [name, f'<span class="{cls}">{html.escape(status)}</span>', html.escape(str(r.get("frames") or "")),
                 _num(r.get("fitness_mean"), ".3f"), _num(r.get("ms_per_frame"), ".1f"), _num(r.get("wall_s"), ".1f"),
                 html.escape(str(r.get("worker") or "")), html.escape(" | ".join(warnings) if isinstance(warnings, list)
                                                                        else str(warnings)),
                 html.escape(str(r.get("error") or ""))]
        body.append("<tr>" + "".join(f'<td{" class=num" if 2 <= k <= 5 else ""}>{c}</td>'
                                     for k, c in enumerate(cells)) + "</tr>")
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>swarmcap session "
            f"{html.escape(session.name)}</title><style>{CSS}</style></head><body>\n"
            f"<h1>swarmcap session</h1><p class=\"sub\">{html.escape(str(session))} &middot; {done} of {len(rows)} "
            f"trials done &middot; page made {time.strftime('%Y-%m-%d %H:%M')}</p>\n"
            f"<table>{head}\n" + "\n".join(body) + "\n</table>\n"
            "<p>Each trial's outputs are in its folder beside this page; session.csv holds the same rows.</p>\n"
            "</body></html>\n")
