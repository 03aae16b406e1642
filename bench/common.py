"""What every benchmark shares: the machine it ran on, its report (a table and the targets
met or missed), written as JSON for bench/run_all.py and printed as markdown.

A report is {"name", "title", "machine", "columns", "rows", "targets", "notes"}; a target is
{"what", "target", "measured", "met", "why"} ("why": the reason when missed, or None).
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory_gib = None
    try:
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory_gib = round(pages / 2**30, 1)
    except (ValueError, OSError):
        pass
    return {"host": platform.node(), "cpu": model, "cores": os.cpu_count(),
            "memory_gib": memory_gib, "system": platform.platform(),
            "python": platform.python_version()}


def target(what: str, target_text: str, measured: str, met: bool, why: str | None = None
           ) -> dict:
    return {"what": what, "target": target_text, "measured": measured, "met": bool(met),
            "why": None if met else why}


def report(name: str, title: str, columns: list[str], rows: list[dict],
           targets: list[dict] | None = None, notes: list[str] | None = None) -> dict:
    return {"name": name, "title": title, "machine": machine(), "columns": columns,
            "rows": rows, "targets": targets or [], "notes": notes or []}


def markdown(result: dict) -> str:
    lines = [f"### {result['title']}", ""]
    columns = result["columns"]
    lines += ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(c)) for c in columns) + " |"
              for row in result["rows"]]
    if result["targets"]:
        lines += ["", "| target | wanted | measured | met |", "|---|---|---|---|"]
        lines += [f"| {t['what']} | {t['target']} | {t['measured']} | "
                  f"{'yes' if t['met'] else 'no: ' + (t['why'] or 'missed')} |"
                  for t in result["targets"]]
    lines += [f"- {note}" for note in result["notes"]]
    return "\n".join(lines) + "\n"


def emit(result: dict, json_path: str | Path | None) -> None:
    """Print the markdown; write the JSON (to json_path, or bench/results/<name>.json)."""
    print(markdown(result))
    path = Path(json_path) if json_path else RESULTS / f"{result['name']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"
    return str(value)
