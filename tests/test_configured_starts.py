"""Configured String starts: a copy of a controller FMU made by cosim/export/fmu_copy.py, whose
``resources/start_values/<name>.txt`` gives a String parameter its start (fmus/guard.py
configured_start for the pythonfmu FMU, fmus/native/fmi2/cosim.c for the native one), so that a
host that sets no String (OMSimulator from an SSP) still runs the scenario's reference.

Both twins, alike: the copy's description tells its new start and GUID; an instance starts with
the text, and fmi2Reset comes back to it; driven with the same inputs, the copy with nothing set
gives bitwise the torques of the original with the String set by the host; a file that is not
UTF-8, holds NUL, is too long or is refused by the parameter's check fails fmi2Instantiate with
a log naming the file.
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from cosim.export.fmu_copy import GUID_SUFFIX, configured_copy
from cosim.fmu_build import build
from cosim.master.slave import FMIError
from cosim.scenario.format import load_scenario
from cosim.system import controller_parameters
from fmus.guard import MAX_START_TEXT, START_VALUES
from tests.fmu_support import STATE, Slave, built_fmus, extracted  # noqa: F401

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
KINDS = ("MHHinfController", "MHHinfControllerNative")
RELAXATION = "least_r"  # a second String, not at its start ("joint")


@pytest.fixture(scope="module")
def fmus(built_fmus: dict[str, Path]) -> dict[str, Path]:
    folder = built_fmus["WMRPlant"].parent
    build(["MHHinfControllerNative"], folder, log=lambda _m: None)
    return {kind: folder / f"{kind}.fmu" for kind in KINDS}


@pytest.fixture(scope="module")
def circle() -> dict[str, float | str]:
    """The controller parameters of scenarios/reference_circle.toml (its reference a JSON String)."""
    params = dict(controller_parameters(load_scenario(SCENARIOS / "reference_circle.toml")))
    assert isinstance(params["reference"], str) and '"circle"' in params["reference"]
    return params


def strings_of(slave: Slave) -> dict[str, str]:
    """The String parameters' values of an instance, by name."""
    names = [v.name for v in slave.md.modelVariables if v.type == "String" and v.causality == "parameter"]
    vrs = [slave.variables[n].valueReference for n in names]
    return {n: b.decode() for n, b in zip(names, slave._fmu.getString(vrs), strict=True)}


@pytest.mark.parametrize("kind", KINDS)
def test_a_copy_starts_with_its_texts_and_its_description_says_so(fmus, circle, kind, tmp_path: Path) -> None:
    starts = {"reference": str(circle["reference"]), "relaxation": RELAXATION}
    copy = configured_copy(fmus[kind], tmp_path / f"{kind}.fmu", starts=starts)
    assert validate_fmu(str(copy)) == []
    md, original = read_model_description(str(copy)), read_model_description(str(fmus[kind]))
    assert re.fullmatch(re.escape(original.guid + GUID_SUFFIX) + "[0-9a-f]{16}", md.guid)
    assert {v.name: v.start for v in md.modelVariables if v.name in starts} == starts
    assert [v.name for v in md.modelVariables] == [v.name for v in original.modelVariables]
    again = configured_copy(copy, tmp_path / "again.fmu", starts={"relaxation": "ladder"})
    assert read_model_description(str(again)).guid.count(GUID_SUFFIX) == 1  # one suffix, a new digest
    assert read_model_description(str(again)).guid != md.guid
    with Slave(copy, "configured") as s:
        assert strings_of(s) == starts
        s._fmu.setString([s.variables["relaxation"].valueReference], ["joint"])
        assert strings_of(s)["relaxation"] == "joint"
        assert s.reset() == 0
        assert strings_of(s) == starts  # fmi2Reset comes back to the configured start
    with Slave(fmus[kind], "original") as s:  # the original keeps its own starts
        assert strings_of(s) == {"reference": "", "relaxation": "joint"}


def drive(path: Path, params: dict[str, float | str], strings: bool, n: int = 30) -> np.ndarray:
    """The torques of ``n`` sampling instants (Ts = 0.2 s) of the controller at ``path`` fed a
    measurement that moves along the circle with an offset; the parameters ``params`` set (the
    String ones only if ``strings``)."""
    with Slave(path, "driven") as s:
        numbers = {k: float(v) for k, v in params.items() if not isinstance(v, str)}
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.set(numbers)
        if strings:
            texts = {k: v for k, v in params.items() if isinstance(v, str)}
            s._fmu.setString([s.variables[k].valueReference for k in texts], list(texts.values()))
        s.exit_initialization_mode()
        torques = []
        for k in range(n):
            t = 0.2 * k
            angle = 0.3 * t
            xi = (np.sin(angle) + 0.05, 1.0 - np.cos(angle) - 0.3, angle + 0.2, 0.25, 0.3)
            s.set(dict(zip(STATE, map(float, xi), strict=True)))
            torques.append(s.get_many(["tau1", "tau2", "status"]))
            assert s.do_step(t, 0.2) == 0
        return np.array(torques)


@pytest.mark.parametrize("kind", KINDS)
def test_the_copy_with_nothing_set_runs_as_the_original_with_the_strings_set(fmus, circle, kind, tmp_path):
    starts = {"reference": str(circle["reference"])}
    copy = configured_copy(fmus[kind], tmp_path / f"{kind}.fmu", starts=starts)
    want = drive(fmus[kind], circle, strings=True)
    got = drive(copy, circle, strings=False)
    assert np.array_equal(got, want)
    assert not np.array_equal(want, drive(fmus[kind], circle, strings=False))  # the reference matters


#: A reference both controllers take (the circle), as JSON.
CIRCLE = b'{"kind": "circle", "radius": 1.0, "speed": 0.3, "clockwise": false}'
#: Files that must fail the instantiation: {what: (parameter, bytes, what the log says)}. Each but
#: the first two would be taken without the check that refuses it (what follows a NUL is not
#: read by C; JSON allows the spaces), or is refused by that check's words only.
BAD = {
    "refused by its check": ("reference", b'{"kind": "spiral"}', "reference refused"),
    "an empty relaxation": ("relaxation", b"", "relaxation refused"),
    "a NUL": ("reference", CIRCLE + b"\0", "must be UTF-8 text"),
    "too long": ("reference", CIRCLE + b" " * (MAX_START_TEXT + 1 - len(CIRCLE)), "must be UTF-8 text"),
    "a byte that is no UTF-8": ("reference", CIRCLE + b"\xff", "must be UTF-8 text"),
    "an overlong form": ("reference", CIRCLE + b"\xc0\xa0", "must be UTF-8 text"),
    "a surrogate": ("reference", CIRCLE + b"\xed\xa0\x80", "must be UTF-8 text"),
    "beyond U+10FFFF": ("reference", CIRCLE + b"\xf4\x90\x80\x80", "must be UTF-8 text"),
    "a cut sequence": ("reference", CIRCLE + b"\xe2\x82", "must be UTF-8 text"),
}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("why", list(BAD))
def test_a_bad_configured_start_fails_the_instantiation_naming_the_file(fmus, kind, why, tmp_path) -> None:
    name, data, said = BAD[why]
    copy = configured_copy(fmus[kind], tmp_path / "bad.fmu", resources={f"{START_VALUES}/{name}.txt": data})
    with pytest.raises(FMIError, match="fmi2Instantiate returned Error") as refused:
        Slave(copy, "bad")
    assert f"{START_VALUES}/{name}.txt" in str(refused.value) and said in str(refused.value), refused.value


@pytest.mark.parametrize("kind", KINDS)
def test_a_start_of_the_largest_size_is_taken(fmus, kind, tmp_path) -> None:
    data = CIRCLE + b" " * (MAX_START_TEXT - len(CIRCLE))  # the circle, and spaces JSON allows
    copy = configured_copy(fmus[kind], tmp_path / "large.fmu",
                           resources={f"{START_VALUES}/reference.txt": data})
    with Slave(copy, "large") as s:
        assert strings_of(s)["reference"].encode() == data


def test_configured_copy_refuses_what_no_fmu_would_take(fmus, tmp_path: Path) -> None:
    source = fmus["MHHinfControllerNative"]
    for starts, said in (({"a1": "2.0"}, "'a1' is not a String parameter"),
                         ({"nonesuch": "x"}, "'nonesuch' is not a String parameter"),
                         ({"reference": "a\0b"}, "holds U\\+0000, which XML 1.0"),
                         ({"reference": "a\x01b"}, "holds U\\+0001"),
                         ({"reference": "a\uffff"}, "holds U\\+FFFF"),
                         ({"reference": "a\ud800"}, "holds U\\+D800"),
                         ({"reference": " " * (MAX_START_TEXT + 1)}, "longer than")):
        with pytest.raises(ValueError, match=said):
            configured_copy(source, tmp_path / "refused.fmu", starts=starts)
        assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_a_copy_may_replace_its_source_and_keeps_what_xml_can_hold(fmus, tmp_path: Path) -> None:
    import shutil

    path = Path(shutil.copy(fmus["MHHinfControllerNative"], tmp_path / "in_place.fmu"))
    text = 'tab\tnew line\ncarriage\r\n & < > " \' é 𝄞'
    assert configured_copy(path, path, starts={"relaxation": text}) == path
    assert validate_fmu(str(path)) == []
    assert {v.name: v.start for v in read_model_description(str(path)).modelVariables}["relaxation"] == text
    assert [p.name for p in tmp_path.iterdir()] == ["in_place.fmu"]


def test_the_native_fmu_takes_its_guid_or_a_configured_copy_of_it_only(fmus) -> None:
    md = read_model_description(str(fmus["MHHinfControllerNative"]))
    cfg = md.guid + GUID_SUFFIX
    forms = {md.guid: True, cfg + "0123456789abcdef": True, md.guid + "x": False, md.guid[:-1]: False,
             cfg: False, cfg + "0123456789abcde": False, cfg + "0123456789abcdef0": False,
             cfg + "0123456789ABCDEF": False, md.guid + "+0123456789abcdef": False}
    for guid, takes in forms.items():
        fmu = FMU2Slave(guid=guid, unzipDirectory=str(extracted(fmus["MHHinfControllerNative"])),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="guid")
        try:
            fmu.instantiate()
            took = True
            fmu.freeInstance()
        except Exception as exc:  # fmpy's words when fmi2Instantiate returns NULL
            assert str(exc) == "Failed to instantiate model", exc
            took = False
        fmu.freeLibrary()
        assert took == takes, guid


def test_copies_that_start_differently_have_guids_of_their_own(fmus, circle, tmp_path: Path) -> None:
    """OMSimulator unpacks one FMU per GUID: two copies of one GUID would share a folder."""
    source = fmus["MHHinfControllerNative"]
    guids = {read_model_description(str(configured_copy(source, tmp_path / f"{i}.fmu", starts=starts))).guid
             for i, starts in enumerate(({"relaxation": "ladder"}, {"relaxation": "least_r"},
                                         {"reference": str(circle["reference"])},
                                         {"reference": str(circle["reference"]), "relaxation": "ladder"}))}
    assert len(guids) == 4
    again = configured_copy(source, tmp_path / "again.fmu", starts={"relaxation": "ladder"})
    assert read_model_description(str(again)).guid in guids  # the same configuration, the same GUID
