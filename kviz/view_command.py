"""`kviz view PATH [--web]` and `kviz screenshot PATH --out PNG`: a recording, a session or
one `.rrd` in the Rerun viewer that ships with rerun-sdk.

PATH may be a recording folder (its sensor files, analysis.rrd and, for a simulated walk, the
session's truth/<walk>/truth.rrd open together: they share one recording id), a session folder
(its calibration.rrd), a study report folder (study.rrd) or a single `.rrd`. Each kviz file
carries its own default blueprint (gait, calibration, study); the first file's is used, so a
recording's analysis.rrd goes first. The headless screenshot can fire before a large
recording (depth images: ~100 MB a walk) has loaded (../shared/RERUN-0.41.md).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from kviz.errors import file_error
from kviz.store import CALIBRATION_DIR

WEB_PORT = 9090
GRPC_PORT = 9876


def add_view_parsers(commands) -> None:
    view = commands.add_parser(
        "view", help="open a recording, session or .rrd in the Rerun viewer",
        description="Opens every .rrd of a recording (with its analysis and, if simulated, "
        "its truth), a session's calibration.rrd, a study's study.rrd, or one file, in the "
        "native viewer; --web serves the web viewer on localhost and prints its address.")
    view.add_argument("path", type=Path, metavar="PATH")
    view.add_argument("--web", action="store_true", help="serve the web viewer on localhost")
    view.add_argument("--blueprint", metavar="NAME",
                      help="lay the viewer out with NAME.rbl from beside the files (gait, "
                      "calibration, study)")
    view.add_argument("--dry-run", action="store_true",
                      help="print the files and the command, start nothing")
    view.set_defaults(run=run_view)
    screenshot = commands.add_parser(
        "screenshot", help="a headless picture of what the viewer shows",
        description="Runs the native viewer headlessly (software Vulkan: Debian's "
        "mesa-vulkan-drivers) on the same files as `kviz view` and saves a PNG.")
    screenshot.add_argument("path", type=Path, metavar="PATH")
    screenshot.add_argument("--out", type=Path, required=True, metavar="PNG")
    screenshot.add_argument("--blueprint", metavar="NAME",
                            help="lay the viewer out with NAME.rbl from beside the files")
    screenshot.add_argument("--size", default="1600x1000", metavar="WxH",
                            help="window size in points (default 1600x1000)")
    screenshot.set_defaults(run=run_screenshot)


def files_to_view(path: Path) -> list[Path]:
    path = Path(path)
    if path.is_file():
        if path.suffix != ".rrd":
            raise file_error(path, "not an .rrd file")
        return [path]
    if not path.is_dir():
        raise file_error(path, "no such file or folder")
    # The viewer takes the default blueprint of the first file: the analysis's, if any.
    files = sorted(path.glob("*.rrd"), key=lambda p: (p.name != "analysis.rrd", p.name))
    truth = path.parent / "truth" / path.name / "truth.rrd"
    if files and truth.is_file():
        files.append(truth)
    capture = path / "capture.rbl"
    if files and files[0].name != "analysis.rrd" and capture.is_file():
        files.append(capture)  # not analysed yet: lay out what the sensors delivered
    calibration = path / CALIBRATION_DIR / "calibration.rrd"
    if not files and calibration.is_file():
        files = [calibration]
    if not files and (path / "study" / "study.rrd").is_file():
        files = [path / "study" / "study.rrd"]
    if not files:
        raise file_error(path, "no .rrd files to view here (a recording, a calibrated session "
                         "or a study report)")
    return files


def with_blueprint(files: list[Path], name: str | None) -> list[Path]:
    """The files, and NAME.rbl found beside any of them (an error if none has it)."""
    if not name:
        return files
    for folder in dict.fromkeys(f.parent for f in files):
        candidate = folder / f"{name}.rbl"
        if candidate.is_file():
            return [*files, candidate]
    raise file_error(files[0].parent, f"no {name}.rbl beside the files (known: gait, "
                     "calibration, study; written with analysis.rrd, calibration.rrd, study.rrd)")


def rerun_binary() -> Path:
    """The viewer binary inside the rerun-sdk package (the `rerun` script wraps it)."""
    import rerun_cli

    binary = Path(rerun_cli.__file__).parent / "rerun"
    if not binary.is_file():
        raise FileNotFoundError(f"no Rerun viewer binary at {binary}")
    return binary


def run_view(args) -> int:
    files = with_blueprint(files_to_view(args.path), args.blueprint)
    command = [str(rerun_binary()), *map(str, files)]
    if args.web:
        command[1:1] = ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                        str(WEB_PORT), "--port", str(GRPC_PORT)]
        print(f"web viewer: http://127.0.0.1:{WEB_PORT}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A"
              f"{GRPC_PORT}%2Fproxy  (Ctrl+C stops it)")
    print("viewing " + " ".join(map(str, files)))
    if args.dry_run:
        print(" ".join(command))
        return 0
    if not args.web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("no display here: try --web, or kviz screenshot", file=sys.stderr)
    return subprocess.run(command, check=False).returncode


def run_screenshot(args) -> int:
    files = with_blueprint(files_to_view(args.path), args.blueprint)
    out = args.out.resolve()
    if not out.parent.is_dir():
        raise file_error(out, "its folder does not exist")
    with tempfile.TemporaryDirectory() as settings:
        # The viewer writes analytics settings under XDG folders: keep them out of $HOME.
        env = {**os.environ, "XDG_CONFIG_HOME": settings, "XDG_DATA_HOME": settings}
        done = subprocess.run(
            # --new: never hand the files to a viewer already running on the default port.
            [str(rerun_binary()), "--headless", "--new", "--screenshot-to", str(out),
             "--window-size", args.size, *map(str, files)],
            capture_output=True, text=True, timeout=300, env=env, check=False)
    if done.returncode != 0 or not out.is_file():
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise file_error(out, f"the headless viewer made no picture ({last})")
    print(f"wrote {out}")
    return 0
