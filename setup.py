"""Build script of the coop_dynamics ament_python package.

Used both by ``colcon build`` (ROS install or the venv made by scripts/setup.sh) and by
``pip install [-e] .``.  Data files are globbed when the build runs, so a new config file
or a new bag folder under ``bags/`` is picked up without editing this file.
"""

import os
from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE_NAME = "coop_dynamics"
HERE = os.path.dirname(os.path.abspath(__file__))


def _relative(path):
    """Return ``path`` relative to this file's folder (setup.py runs with cwd there)."""
    return os.path.relpath(path, HERE)


def _config_files():
    """Every config/*.yaml (the URDF files they use, config/urdf/*; the study specs, config/studies/*.yaml),
    installed to share/coop_dynamics/config."""
    out = []
    for sub, pattern in (("", "*.yaml"), ("urdf", "*"), ("studies", "*.yaml")):
        files = sorted(f for f in glob(os.path.join(HERE, "config", sub, pattern)) if os.path.isfile(f))
        if files:
            out.append(
                (os.path.join("share", PACKAGE_NAME, "config", sub).rstrip(os.sep), [_relative(f) for f in files])
            )
    return out


def _bag_files():
    """Every file below bags/, keeping its folder: bags/<name>/x -> share/.../bags/<name>/x.

    A rosbag2 bag is a folder (``<name>/metadata.yaml`` + ``<name>/<name>_0.mcap``).
    A missing or empty bags/ folder gives no entries.
    """
    root = os.path.join(HERE, "bags")
    entries = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        files = sorted(
            os.path.join(dirpath, f)
            for f in filenames
            if not f.startswith(".") and os.path.isfile(os.path.join(dirpath, f))
        )
        if not files:
            continue
        rel_dir = os.path.relpath(dirpath, root)
        target = os.path.join("share", PACKAGE_NAME, "bags")
        if rel_dir != os.curdir:
            target = os.path.join(target, rel_dir)
        entries.append((target, [_relative(f) for f in files]))
    return entries


# The compiled closed-chain kernel of every system (coop_dynamics/dynamics/kernel.py): the Python glue in
# _chain_kernel.c, the numerics in csrc/ one family per file (csrc/kernel.h is the index). Optional: without a
# C compiler the build goes on and the package uses its numpy reference path.
KERNEL_DIR = "coop_dynamics/dynamics"
CHAIN_KERNEL = Extension(
    "coop_dynamics.dynamics._chain_kernel",
    sources=[KERNEL_DIR + "/_chain_kernel.c"]
    + sorted(_relative(f) for f in glob(os.path.join(HERE, KERNEL_DIR, "csrc", "*.c"))),
    depends=sorted(_relative(f) for f in glob(os.path.join(HERE, KERNEL_DIR, "csrc", "*.h")))
    + [KERNEL_DIR + "/_chain_kernel_glue.h"],
    # -fvisibility=hidden: the families' functions are shared between the kernel's files only (the module
    # exports PyInit__chain_kernel alone, so no other library's symbols can interpose on them);
    # -Wno-maybe-uninitialized: every size is checked against the constants before use
    extra_compile_args=["-O3", "-std=c99", "-fvisibility=hidden", "-Wno-maybe-uninitialized"],
    optional=True,
)

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(
        where=HERE,
        include=["coop_dynamics", "coop_dynamics.*", "msg_adapters", "msg_adapters.*"],
        exclude=["test*", "benchmarks*"],
    ),
    # py.typed: the packages' inline types (PEP 561); the .pyi: those of the compiled kernel
    package_data={
        "coop_dynamics": ["py.typed"],
        "coop_dynamics.dynamics": ["_chain_kernel.pyi"],
        "msg_adapters": ["py.typed"],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        *_config_files(),
        (
            "share/" + PACKAGE_NAME + "/launch",
            sorted(_relative(f) for f in glob(os.path.join(HERE, "launch", "*.launch.py"))),
        ),
        *_bag_files(),
    ],
    ext_modules=[CHAIN_KERNEL],
    python_requires=">=3.10",
    # rclpy and the message packages are deliberately absent: they come from the ROS
    # wheels (requirements/ros.txt) or from the ROS installation.
    install_requires=[
        "numpy",
        "scipy",
        "pyyaml",
        "matplotlib",
        "mcap",
        "mcap-ros2-support",
        "rosbags",
    ],
    # `coop-dynamics study` runs on Dask (coop_dynamics/cli/study.py; a clear error without it), with
    # its dashboard (bokeh) and --format parquet (pyarrow): pip install 'coop_dynamics[study]'.
    # Pinned as in requirements/test.txt.
    extras_require={"study": ["dask==2026.8.0", "distributed==2026.8.0", "bokeh==3.9.0", "pyarrow==26.0.1"]},
    zip_safe=False,
    maintainer="coop_dynamics developers",
    maintainer_email="coop_dynamics@example.invalid",
    description="Closed-chain dynamics and load-carrying capacity of cooperating manipulators, with ROS 2 nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "coop-dynamics = coop_dynamics.cli.main:main",
            "id_node = coop_dynamics.nodes.id_node:main",
            "plant_node = coop_dynamics.nodes.plant_node:main",
            "reference_node = coop_dynamics.nodes.reference_node:main",
            "recorder_node = coop_dynamics.nodes.recorder_node:main",
            "marker_node = coop_dynamics.nodes.marker_node:main",
            "demo = coop_dynamics.nodes.demo:main",
            "coop_team = coop_dynamics.nodes.team_launcher:main",
        ],
    },
)
