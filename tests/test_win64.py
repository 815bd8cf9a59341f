"""The native FMUs' win64 binaries (cross-compiled by build_fmu.py with mingw-w64), run under
Wine through the C host of examples/c_host/ cross-compiled alike, also as a host that starts
with the x87 precision at 53 bits (Windows' default): the robot, and the controller with the
eight or the circle, compute bitwise what the linux64 binaries compute through the same host
built with cc; with the polyline or the waypoints the torques are within TORQUE_BOUND; and they
read their resources from a folder whose name is not ASCII (fopen on Windows takes the ANSI code
page: the FMI layer opens such a path with _wfopen, fmus/native/fmi2/cosim.c).

The DLLs carry mingw-w64's own sin, cos, atan2 and pow, so those give the same bits on Windows;
hypot comes from msvcrt.dll, Wine's here (docs/known_problems.md). Skipped, with the reason,
where there is no Wine or no mingw-w64 (CI installs both).
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import re
import shutil
import subprocess
import urllib.parse
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.export.fmu_copy import configured_copy, with_samples
from cosim.fmu_build import build
from cosim.scenario.format import load_scenario
from cosim.system import controller_parameters
from fmus.native.build import MINGW
from tests.c_host_support import compile_host, host_arguments, host_rows
from tests.fmu_support import built_fmus  # noqa: F401

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
WINE = shutil.which("wine")
CC = shutil.which("cc") or shutil.which("gcc")
#: The paper's first measurement (ξ_d(0) + [0, −1, π/10, 0.6, 0.4], rounded), held.
MEASUREMENT = {"x": 0.0, "y": -1.0, "phi": 0.44, "v": 0.89, "omega": 0.4}
TABLE = '"time","a"\n0.0,0.0\n0.01,-2.5\n0.015,3.0\n0.02,1e-300\n'
CIRCLE = '{"kind": "circle", "radius": 1.0, "speed": 0.3, "clockwise": false}'
#: A folder name no ANSI code page holds whole.
ODD = "Ünïcode 𝄞"


def _unavailable() -> str | None:
    if WINE is None:
        return "no wine (apt-get install wine64)"
    if shutil.which(MINGW) is None or CC is None:
        return f"no {MINGW} or no cc"
    return None


pytestmark = [pytest.mark.slow, pytest.mark.skipif(_unavailable() is not None, reason=_unavailable() or "")]


NATIVE = ("MHHinfControllerNative", "WMRPlantNative", "SampledSignalNative")


@pytest.fixture(scope="module")
def native(built_fmus: dict[str, Path]) -> dict[str, Path]:
    """The native FMUs, built beside the session's others (with their win64 binaries)."""
    folder = built_fmus["WMRPlant"].parent
    build(list(NATIVE), folder, log=lambda _m: None)
    return {name: folder / f"{name}.fmu" for name in NATIVE}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The C host for linux64 (cc) and for win64 (mingw-w64), and a Wine prefix of its own."""
    folder = tmp_path_factory.mktemp("hosts")
    compile_host(CC or "cc", folder / "host", "-ldl")
    compile_host(MINGW, folder / "host.exe")
    fp8 = subprocess.run([MINGW, "-print-file-name=CRT_fp8.o"], capture_output=True, text=True,
                         check=True).stdout.strip()
    compile_host(MINGW, folder / "host53.exe", fp8)  # starts with the x87 precision at 53 bits, as Windows'
    return {"linux64": folder / "host", "win64": folder / "host.exe", "win64-53": folder / "host53.exe",
            "prefix": folder / "wine"}


def unpacked(fmu: Path, folder: Path) -> tuple[Path, str, dict[str, str]]:
    """The FMU extracted into ``folder``: (folder, GUID, {variable: value reference})."""
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    md = (folder / "modelDescription.xml").read_text(encoding="utf-8")
    guid = re.search(r'guid="([^"]+)"', md)
    assert guid is not None and (folder / "binaries" / "win64").is_dir()
    return folder, guid.group(1), dict(re.findall(r'name="([^"]+)" valueReference="(\d+)"', md))


def run(hosts: dict[str, Path], platform: str, folder: Path, args: list[str],
        resources: str | None = None) -> np.ndarray:
    """The host's rows (time and the outputs) for the FMU extracted in ``folder``."""
    # Wine names Unix files by the locale's character set: UTF-8, as the file system's names are
    env = {"PATH": "/usr/bin:/bin", "HOME": str(hosts["prefix"].parent), "LANG": "C.UTF-8"}
    command = [str(hosts["linux64"]), str(folder)]
    if platform.startswith("win64"):
        env.update(WINEPREFIX=str(hosts["prefix"]), WINEDEBUG="-all")
        command = [WINE or "wine", str(hosts[platform]), f"Z:{folder}"]
    if resources is not None:
        env["FMI2_HOST_RESOURCES"] = resources
    done = subprocess.run([*command, *args], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, f"{platform}: {done.stderr[-2000:]}"
    return host_rows(done.stdout)


def controller_args(guid: str, vr: dict[str, str], n: int) -> list[str]:
    return host_arguments("MHHinfControllerNative", guid, vr, 0.2, n, MEASUREMENT,
                          ("tau1", "tau2", "gamma", "x_d", "eps"))


#: The references of the shipped scenarios, and how far the win64 controller's torque may be from
#: the linux64 one's [N·m]: 0 (bitwise) for the eight. The others' evaluation calls pow with
#: whole exponents, hypot, atan2 (references/, reference.c), which mingw-w64's library (and
#: msvcrt's hypot) round otherwise than glibc's for some arguments, and the LMI of (31) turns a
#: last bit into torque. Measured: the circle's torques bitwise (its γ 1.4e-10 off), the
#: polyline's 1.25e-6 N·m, the waypoints' 9.9e-6 N·m; the bound is five times the largest.
REFERENCES = {"eight": None, "circle": "reference_circle", "polyline": "reference_polyline",
              "waypoints": "reference_waypoints_scaled"}
TORQUE_BOUND = {"eight": 0.0, "circle": 5e-5, "polyline": 5e-5, "waypoints": 5e-5}


@pytest.mark.parametrize("reference", list(REFERENCES))
def test_the_win64_controller_computes_what_the_linux64_one_does(native, hosts, tmp_path, reference) -> None:
    """101 LMIs of (31) with the measurement held, by both win64 hosts (one starting with the x87
    precision at 53 bits: the solver sets the 64 bits its long double needs)."""
    fmu = native["MHHinfControllerNative"]
    if REFERENCES[reference] is not None:
        scenario = load_scenario(SCENARIOS / f"{REFERENCES[reference]}.toml")
        text = str(controller_parameters(scenario)["reference"])
        fmu = configured_copy(fmu, tmp_path / "configured.fmu", starts={"reference": text})
    folder, guid, vr = unpacked(fmu, tmp_path / "controller")
    args = controller_args(guid, vr, 100)
    linux = run(hosts, "linux64", folder, args)
    assert linux.shape == (101, 6) and np.any(linux[:, 1] != linux[0, 1])
    for platform in ("win64", "win64-53"):
        windows = run(hosts, platform, folder, args)
        if TORQUE_BOUND[reference] == 0.0:
            np.testing.assert_array_equal(windows, linux, err_msg=platform)
        else:
            gap = float(np.max(np.abs(windows[:, 1:3] - linux[:, 1:3])))
            assert gap <= TORQUE_BOUND[reference], f"{platform}: {gap:.3g} N·m"


def test_the_win64_robot_computes_bitwise_what_the_linux64_one_does(native, hosts, tmp_path) -> None:
    folder, guid, vr = unpacked(native["WMRPlantNative"], tmp_path / "robot")
    inputs = {"tau1": 1.5, "tau2": -1.0, "w1": 2.0, "phi0": 0.3, "v0": 0.5}
    args = host_arguments("WMRPlantNative", guid, vr, 0.01, 1000, inputs,
                          ("x", "y", "phi", "v", "omega", "tau1_applied"))
    linux = run(hosts, "linux64", folder, args)
    assert linux.shape == (1001, 7) and linux[-1, 3] != linux[0, 3]
    for platform in ("win64", "win64-53"):
        windows = run(hosts, platform, folder, args)
        np.testing.assert_array_equal(windows, linux, err_msg=platform)


def test_resources_in_a_folder_whose_name_is_not_ascii(native, hosts, tmp_path) -> None:
    """The sampled signal's table and the controller's configured reference, read from
    ``Ünïcode 𝄞/resources`` (the resource URI percent-encoded, as RFC 3986 wants)."""
    signal = with_samples(native["SampledSignalNative"], TABLE, tmp_path / "signal.fmu")
    folder, guid, vr = unpacked(signal, tmp_path / "signal")
    odd = tmp_path / ODD / "resources"
    shutil.copytree(folder / "resources", odd)
    uri = "file:///Z:" + urllib.parse.quote(str(odd))
    args = host_arguments("SampledSignalNative", guid, vr, 0.005, 5, {}, ("y",))
    want = run(hosts, "linux64", folder, args)
    np.testing.assert_array_equal(want[:, 1], [0.0, 0.0, -2.5, 3.0, 1e-300, 1e-300])
    np.testing.assert_array_equal(run(hosts, "win64", folder, args, uri), want)

    controller = configured_copy(native["MHHinfControllerNative"], tmp_path / "circle.fmu",
                                 starts={"reference": CIRCLE})
    folder, guid, vr = unpacked(controller, tmp_path / "circle")
    odd = tmp_path / ODD / "circle"
    shutil.copytree(folder / "resources", odd)
    uri = "file:///Z:" + urllib.parse.quote(str(odd))
    args = controller_args(guid, vr, 5)
    want = run(hosts, "linux64", folder, args)
    got = run(hosts, "win64", folder, args, uri)
    np.testing.assert_array_equal(got, want)
    plain, _, _ = unpacked(native["MHHinfControllerNative"], tmp_path / "eight")
    eight = run(hosts, "linux64", plain, args)
    assert not np.array_equal(want[:, 4], eight[:, 4])  # x_d is the circle's: the start was read
