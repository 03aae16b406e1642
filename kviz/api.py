"""Scripted analysis: the steps of `kviz analyze` as a small Python API over the store.

    from kviz import api
    recording = api.open_recording("recordings/study/S01/2026-12-12/walk01")
    k1 = recording.skeletons("K1")                  # times_s, positions_m (n, 25, 3), states
    report = api.analyse(recording, fusion="robust", sensors="all")
    report.analysis.fused_m                         # (n_frames, 25, 3) world frame
    steps = api.steps_frame(report)                 # pandas DataFrame, steps.csv columns
    study = api.analyse_study("recordings/study", fusion="paper", processes=2)

Everything is read from the recordings' `.rrd` files; nothing is written unless asked
(`write=True`). Recordings of a study are analysed in a process pool.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

from gait.pipeline import AnalysisOptions, FusionMethod, ResidualOffsets
from gait.steps import PlacementRule
from kviz.analysis import AnalysisReport, analyse_recording, write_outputs
from kviz.recording import Recording
from kviz.steps_csv import step_rows
from kviz.vocabulary import STEP_COLUMNS

__all__ = ["analyse", "analyse_study", "find_recordings", "open_recording", "steps_frame"]


def open_recording(path: str | Path, *, verify: bool = True,
                   calibration_file: str | Path | None = None) -> Recording:
    """A recording folder of the store, its files checked against the manifest; world poses
    from the session's calibration.toml unless another file is given."""
    return Recording.open(path, verify=verify, calibration_file=calibration_file)


def find_recordings(root: str | Path) -> list[Path]:
    """Every recording folder (one with a manifest.json) below a folder, sorted."""
    return sorted(p.parent for p in Path(root).rglob("manifest.json"))


def analyse(recording: Recording | str | Path, *, fusion: str = "robust",
            sensors: str | tuple[str, ...] = "all", keep_first_steps: bool = False,
            clock_offsets_s: dict[str, float] | None = None, offsets: str = "estimate",
            calibration_file: str | Path | None = None, write: bool = False,
            replace: bool = False, placement: str = "stance_median") -> AnalysisReport:
    if not isinstance(recording, Recording):
        recording = open_recording(recording, calibration_file=calibration_file)
    options = AnalysisOptions(
        fusion=FusionMethod(fusion), sensors=sensors,
        exclude_first_left_step=not keep_first_steps,
        exclude_first_right_stride=not keep_first_steps,
        clock_offsets_s=dict(clock_offsets_s or {}),
        residual_offsets=ResidualOffsets(offsets),
        placement=PlacementRule(placement),
    )
    report = analyse_recording(recording, options)
    if write:
        write_outputs(report, replace=replace)
    return report


def steps_frame(report: AnalysisReport) -> pd.DataFrame:
    """The steps of one analysis, one row per step, numbers as floats (NaN where undefined)."""
    rows = step_rows(report.steps, report.recording.name,
                     report.recording.manifest.subject or "")
    frame = pd.DataFrame(rows, columns=list(STEP_COLUMNS))
    numeric = [c for c in STEP_COLUMNS if c.endswith(("_m", "_s"))]
    frame[numeric] = frame[numeric].apply(pd.to_numeric, errors="coerce")
    return frame


def _analyse_one(task: tuple[Path, dict]) -> tuple[pd.DataFrame, dict]:
    path, kwargs = task
    report = analyse(path, **kwargs)
    summary = {"recording": report.recording.name, "path": str(path),
               "subject": report.recording.manifest.subject,
               "n_steps": len(report.steps),
               "walking_speed_m_s": report.analysis.gait.walking_speed_m_s_,
               "warnings": len(report.warnings)}
    return steps_frame(report), summary


def analyse_study(root: str | Path, *, processes: int = 2, **kwargs
                  ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every recording below `root`: (all steps, one summary row per recording)."""
    tasks = [(path, kwargs) for path in find_recordings(root)]
    if processes <= 1:
        results = [_analyse_one(task) for task in tasks]
    else:
        with ProcessPoolExecutor(max_workers=processes) as pool:
            results = list(pool.map(_analyse_one, tasks))
    steps = pd.concat([r[0] for r in results], ignore_index=True) if results else (
        pd.DataFrame(columns=list(STEP_COLUMNS)))
    return steps, pd.DataFrame([r[1] for r in results])
