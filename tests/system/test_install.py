"""The built wheel, installed outside the checkout, carries every entry point and the shipped configs.

The wheel is built from the checkout and installed without its dependencies into a fresh venv
in a temporary directory; the dependencies come from the test venv's site-packages through a
.pth file (the issue's "reuse the test venv's site-packages", so no download). Every command runs
from that directory, where no checkout is in reach.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from stack.launch import ROOT

pytestmark = pytest.mark.slow
ENTRY_POINTS = ("mhg-gateway", "mhg-cli", "mhg-vehicle-sim", "mhg-mocap", "mhg-router", "mhg-netfault")


def _run(venv: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        [str(venv / "bin" / args[0]), *args[1:]],
        cwd=venv.parent,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("install")
    wheels = work / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--quiet",
            "--no-deps",
            "-w",
            str(wheels),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = wheels.glob("mpc_hil_gateway-*.whl")
    venv = work / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=60)
    site = Path(sysconfig.get_paths(vars={"base": str(venv), "platbase": str(venv)})["purelib"])
    (site / "test-venv-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return venv


def test_the_wheel_is_what_runs_and_carries_the_configs(installed: Path) -> None:
    where = _run(
        installed, "python", "-c", "import gateway, mhg_configs; print(gateway.__file__); print(mhg_configs.__file__)"
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(installed) and not Path(line).is_relative_to(ROOT), line


@pytest.mark.parametrize("command", ENTRY_POINTS)
def test_every_entry_point_has_help_and_version(installed: Path, command: str) -> None:
    helped = _run(installed, command, "--help")
    assert helped.returncode == 0 and "usage:" in helped.stdout, helped.stderr
    version = _run(installed, command, "--version")
    assert version.returncode == 0 and version.stdout.strip() == "0.1.0", version.stdout + version.stderr


def test_every_shipped_config_checks_from_the_wheel(installed: Path) -> None:
    found = _run(installed, "python", "-c", "import importlib.resources as r; print(r.files('mhg_configs'))")
    configs = Path(found.stdout.strip())
    checks = [
        *(("mhg-gateway", "--check-config", str(p)) for p in sorted((configs / "gateway").glob("*.toml"))),
        *(("mhg-vehicle-sim", "--check-config", str(p)) for p in sorted((configs / "sim").glob("*.toml"))),
        *(("mhg-mocap", "--check-config", str(p)) for p in sorted((configs / "mocap").glob("*.toml"))),
    ]
    assert len(checks) == 8  # gateway demo + fleet, sim demo + demo-ardupilot + fleet, mocap ros2 + sim + vicon
    for check in checks:
        result = _run(installed, *check)
        assert result.returncode == 0, f"{check}: {result.stdout}{result.stderr}"
    assert _run(installed, "mhg-gateway").returncode == 2  # no config: nothing binds, nothing flies
