"""The one setup() of the three ament_python packages, for `colcon build` of a workspace that
holds this repository (each package's setup.py calls it; `make setup` installs the same code
from pyproject.toml instead).

The Python package is the package's folder itself (fluid_sim_node/ holds package.xml and the
modules), so `package_dir` maps it to "."; fluid_sim_node carries the shared `fluidfish` core
too (every node imports it), evolution_node the `fluidfish_lab` application (the `fluidfish`
command it installs). Executables go to lib/<package>/ (where `ros2 run` looks), the
ament index marker and package.xml to share/, evolution_node's launch/ and config/ with them.
"""

from __future__ import annotations

import os
from pathlib import Path

from setuptools import setup

CONSOLE = {
    "fluid_sim_node": ["fluid_sim_node = fluid_sim_node.entry:main"],
    "controller_node": ["controller_node = controller_node.entry:main"],
    "evolution_node": [
        "evolution_node = evolution_node.entry:main",
        "fluidfish = fluidfish_lab.entry:cli",
    ],
}
EXTRA = {
    "fluid_sim_node": {"fluidfish": "../fluidfish"},
    "evolution_node": {"fluidfish_lab": "../fluidfish_lab"},
}
#: Files a package's modules read at run time (pyproject.toml's [tool.setuptools.package-data]).
PACKAGE_DATA = {"fluidfish_lab.analysis.report": ["templates/*.j2"]}


def ament_setup(package: str) -> None:
    here = Path.cwd()
    packages, package_dir = [], {package: "."}
    for name, folder in [(package, ".")] + list(EXTRA.get(package, {}).items()):
        package_dir[name] = folder
        root = here / folder
        for init in sorted(root.rglob("__init__.py")):
            rel = init.parent.relative_to(root)
            packages.append(".".join([name, *rel.parts]))
    data = [
        ("share/ament_index/resource_index/packages", [f"resource/{package}"]),
        (f"share/{package}", ["package.xml"]),
    ]
    for folder in ("launch", "config"):
        if (here / folder).is_dir():
            files = sorted(str(p) for p in (here / folder).iterdir() if p.is_file())
            data.append((f"share/{package}/{folder}", [os.path.relpath(f, here) for f in files]))
    setup(
        name=package,
        version="0.1.0",
        packages=packages,
        package_dir=package_dir,
        data_files=data,
        package_data={k: v for k, v in PACKAGE_DATA.items() if k in packages},
        entry_points={"console_scripts": CONSOLE[package]},
        zip_safe=False,
    )
