"""Every benchmark in one go (`make bench`): each runs in its own process, one after another
(they measure the same two cores), and writes its JSON; this collects them into
bench/results.md and bench/results.json with the machine named, and says for every target
whether it was met (and by how much it was missed, and why, if not).

    .venv/bin/python bench/run_all.py [--quick] [--only NAME ...]

About ten minutes here (two cores); --quick about four.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench.common import RESULTS, machine, markdown, report, target

BENCH = Path(__file__).resolve().parent

# (name, script, arguments, arguments with --quick), in the order
BENCHMARKS = (
    ("analyze_speed", "analyze_speed.py", [], ["--quick"]),
    ("calibration_speed", "calibration_speed.py", [], ["--quick"]),
    ("capture_rate", "capture_rate.py", [], ["--quick"]),
    ("capture_clients", "capture_clients.py", ["--clients", "2", "6", "16", "--seconds", "10"],
     ["--clients", "2", "6", "--seconds", "5"]),
    ("rerun_io", "rerun_io.py", [], ["--quick"]),
    ("memory", "memory.py", [], []),
    ("accuracy_summary", "accuracy_summary.py", [], ["--quick"]),
)


def run_one(name: str, script: str, arguments: list[str]) -> dict:
    json_path = RESULTS / f"{name}.json"
    json_path.unlink(missing_ok=True)
    # capture_clients writes its own JSON (bench/results/capture_clients.json), the others
    # take --json
    extra = [] if name == "capture_clients" else ["--json", str(json_path)]
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(BENCH / script), *arguments, *extra],
                          capture_output=True, text=True)
    wall_s = time.perf_counter() - start
    if done.returncode != 0 or not json_path.is_file():
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return report(name, f"{name}: did not finish", ["error"], [{"error": last}],
                      [target(f"{name} ran", "exit 0", f"exit {done.returncode}", False, last)],
                      notes=[f"{wall_s:.0f} s"])
    result = json.loads(json_path.read_text())
    if name == "capture_clients":
        result = capture_clients_report(result)
    result.setdefault("notes", []).append(f"benchmark wall time {wall_s:.0f} s")
    return result


def last_result(name: str) -> dict | None:
    """This machine's last run of a benchmark (bench/results/, not committed), else its report
    in the committed bench/results.json, so that --only on a fresh checkout keeps the rest."""
    path = RESULTS / f"{name}.json"
    if path.is_file():
        result = json.loads(path.read_text())
        if name == "capture_clients":
            result = capture_clients_report(result)
        result.setdefault("notes", []).append("from an earlier run (not rerun with --only)")
        return result
    committed = BENCH / "results.json"
    if not committed.is_file():
        return None
    reports = json.loads(committed.read_text()).get("results", [])
    return next((r for r in reports if r.get("name") == name), None)


def capture_clients_report(raw: dict) -> dict:
    """bench/capture_clients.py's own JSON as a common report."""
    wanted = raw["targets"]
    rows, targets = [], []
    for run in raw["runs"]:
        low, high = run["frames_min_max"]
        rows.append({"clients": run["clients"], "start skew ms": run["start_skew_ms"],
                     "stop skew ms": run["stop_skew_ms"],
                     "offset error max ms": run["offset_error_max_ms"],
                     "frames min-max": f"{low}-{high}",
                     "missed frames": run["missed_frames_total"],
                     "fetch+verify s": run["fetch_verify_s"],
                     "CPU busy %": run["cpu_busy_percent"]})
        n = run["clients"]
        targets += [
            target(f"{n} clients: start skew", f"<= {wanted['start_skew_ms']:.1f} ms",
                   f"{run['start_skew_ms']:.1f} ms",
                   run["start_skew_ms"] <= wanted["start_skew_ms"], "clients stalled"),
            target(f"{n} clients: clock offset error", f"< {wanted['offset_error_ms']} ms",
                   f"{run['offset_error_max_ms']:.3f} ms",
                   run["offset_error_max_ms"] < wanted["offset_error_ms"], "sync"),
            target(f"{n} clients: frame counts", "equal within 1", f"{low}-{high}",
                   high - low <= wanted["frame_count_spread"], "drops or stalls"),
            target(f"{n} clients: dropped frames", "0", str(run["missed_frames_total"]),
                   run["missed_frames_total"] == 0, "the machine could not keep up"),
        ]
    return {"name": "capture_clients", "title": "Capture: the server with N skeleton-only "
            f"clients, {raw['seconds']:.0f}-s recordings", "machine": raw["machine"],
            "columns": list(rows[0]) if rows else [], "rows": rows, "targets": targets,
            "notes": ["clients with random offsets (+-1 s), drifts (+-100 ppm) and command "
                      "delays (0-0.5 s)"]}


def write_summary(results: list[dict], total_s: float, quick: bool,
                  only: list[str] | None = None) -> Path:
    here = machine()
    targets = [t for r in results for t in r["targets"]]
    missed = [t for t in targets if not t["met"]]
    lines = ["# kviz benchmarks", "",
             f"Run {datetime.now(UTC):%Y-%m-%d %H:%M} UTC on {here['host']}: {here['cpu']}, "
             f"{here['cores']} cores, {here['memory_gib']} GiB, {here['system']}, Python "
             f"{here['python']}; {'quick' if quick else 'full'} run, {total_s / 60:.1f} min "
             + (f"(rerun: {', '.join(only)}; the others from their last run)." if only
                else "(`make bench`)."), "",
             f"Targets met: {len(targets) - len(missed)} of {len(targets)}."]
    lines += [f"- missed: {t['what']}: wanted {t['target']}, measured {t['measured']} "
              f"({t['why']})" for t in missed]
    lines.append("")
    lines += [markdown(r) for r in results]
    path = BENCH / "results.md"
    path.write_text("\n".join(lines) + "\n")
    (BENCH / "results.json").write_text(json.dumps(
        {"machine": here, "quick": quick, "total_s": total_s, "results": results},
        indent=2) + "\n")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        choices=[b[0] for b in BENCHMARKS])
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    start = time.perf_counter()
    results = []
    for name, script, full, quick in BENCHMARKS:
        if args.only and name not in args.only:
            earlier = last_result(name)  # results.md stays whole: the last run of the rest
            if earlier is not None:
                results.append(earlier)
            continue
        print(f"{name} ...", flush=True)
        results.append(run_one(name, script, quick if args.quick else full))
        print(markdown(results[-1]), flush=True)
    path = write_summary(results, time.perf_counter() - start, args.quick, args.only)
    print(f"wrote {path} and {path.with_suffix('.json')}")


if __name__ == "__main__":
    main()
