"""Make `ros2 run <package> <executable>` find this distribution's nodes in the venv prefix.

`ros2 run` looks for <prefix>/lib/<package>/<executable> and the ament index marker
<prefix>/share/ament_index/resource_index/packages/<package>. setuptools data-files are skipped
by an editable install, and a data-file script keeps a `/usr/bin/env python3` shebang that
finds the wrong interpreter, so the entries are written here instead: each executable is a
two-line shell script that execs the console script pip made in <prefix>/bin (which carries
the venv's interpreter). Each package's package.xml goes to share/<package>/ (rosdep and
`ros2 pkg xml` read it there), and evolution_node's launch/ and config/ folders too
(`ros2 launch evolution_node evolve.launch.xml`). Idempotent.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

NODES = {
    "fluid_sim_node": ["fluid_sim_node"],
    "controller_node": ["controller_node"],
    "evolution_node": ["evolution_node", "fluidfish"],
}


def main() -> int:
    """Write lib/<package>/<executable> launchers and ament index markers under sys.prefix."""
    prefix = Path(sys.prefix)
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    for package, executables in NODES.items():
        (index / package).write_text("")
        share = prefix / "share" / package
        share.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / package / "package.xml", share / "package.xml")
        for folder in ("launch", "config"):
            if (ROOT / package / folder).is_dir():
                shutil.copytree(ROOT / package / folder, share / folder, dirs_exist_ok=True)
        lib = prefix / "lib" / package
        lib.mkdir(parents=True, exist_ok=True)
        for exe in executables:
            target = prefix / "bin" / exe
            if not target.exists():
                print(
                    f"install_ament_entries: console script {target} is missing; "
                    "run `pip install -e .` first",
                    file=sys.stderr,
                )
                return 1
            launcher = lib / exe
            launcher.write_text(f'#!/bin/sh\nexec "{target}" "$@"\n')
            launcher.chmod(0o755)
    print(f"install_ament_entries: ros2 run entries for {', '.join(NODES)} in {prefix}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
