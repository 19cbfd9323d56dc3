"""``scate-view``: open a recorded episode (``.rrd``) in the Rerun viewer.

Example::

    scate-view episode.rrd          # native viewer where a display can show it
    scate-view --web episode.rrd    # serve the web viewer (headless machine, SSH tunnel)

Where no viewer can run here (no display, or rerun-sdk missing), it says how to open the file
elsewhere and exits with status 1.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path

from scate_gym.provenance import package_version
from scate_gym.recording import INSTALL_HINT

__all__ = ["can_show_window", "find_rerun", "how_to_open", "main"]

WEB_VIEWER_PORT = 9090
GRPC_PORT = 9876


def find_rerun() -> str | None:
    """The ``rerun`` executable: next to this Python interpreter, else on ``PATH``, or ``None``."""
    name = "rerun.exe" if os.name == "nt" else "rerun"
    beside = Path(sys.executable).with_name(name)
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def can_show_window() -> bool:
    """Whether a native window can open here: always on Windows and macOS, on other systems only
    with ``DISPLAY`` or ``WAYLAND_DISPLAY`` set."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def how_to_open(path: Path, reason: str) -> str:
    """The message printed when no viewer can run here."""
    version = package_version("rerun-sdk")
    same = f"rerun-sdk=={version}" if version else '"scate-gym[viz]"'
    return "\n".join(
        [
            f"scate-view: cannot open a viewer here ({reason}). To look at {path}:",
            f"  - on a machine with a display: pip install {same}, then  rerun {path.name}",
            f"  - or serve the web viewer from here:  scate-view --web {path}  and open "
            f"http://localhost:{WEB_VIEWER_PORT} through an SSH tunnel "
            f"(ssh -L {WEB_VIEWER_PORT}:localhost:{WEB_VIEWER_PORT} "
            f"-L {GRPC_PORT}:localhost:{GRPC_PORT} HOST)",
            "  - or drag the file into https://app.rerun.io (the viewer must be at least as new "
            f"as the SDK that wrote it{f', {version}' if version else ''})",
        ]
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="scate-view", description=__doc__.splitlines()[0])
    ap.add_argument("path", type=Path, metavar="PATH.rrd", help="recording to open")
    ap.add_argument(
        "--web",
        action="store_true",
        help=f"serve the web viewer on port {WEB_VIEWER_PORT} instead of opening a window",
    )
    ap.add_argument(
        "--print-only",
        action="store_true",
        help="only print how to open the file, start nothing",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    path: Path = args.path
    if path.suffix != ".rrd" or not path.is_file():
        what = "is not a .rrd file" if path.is_file() else "does not exist"
        print(f"scate-view: error: {path} {what}", file=sys.stderr)
        return 2
    if args.print_only:
        print(how_to_open(path, "--print-only"))
        return 0
    rerun = find_rerun()
    if rerun is None:
        print(how_to_open(path, f"rerun-sdk is not installed; run `{INSTALL_HINT}`"))
        return 1
    if args.web:
        command = [rerun, "--web-viewer", "--web-viewer-port", str(WEB_VIEWER_PORT), str(path)]
    elif can_show_window():
        command = [rerun, str(path)]
    else:
        print(how_to_open(path, "no display: DISPLAY and WAYLAND_DISPLAY are unset"))
        return 1
    print("running:", " ".join(command), flush=True)
    try:
        return subprocess.call(command)
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
