"""SignalSource.fmu (cosim/export/signal_source.py): the scenario's signals and events of one input, as an
FMU that gives at every communication point exactly what the Python master's manipulator gives
an input nothing else feeds; and the JSON definitions it is given."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.export.signal_source import SignalSource
from cosim.master.manipulators import Event, InputManipulator, event_definition, event_from_definition
from cosim.master.signals import (
    GaussianNoise,
    Pulse,
    Ramp,
    Step,
    TableSignal,
    WindowedSine,
    signal_definition,
    signal_from_definition,
)
from tests.fmu_support import DISCARD, OK, Slave, built_fmus  # noqa: F401 - the session fixture

H = 0.01  # s
N = 500  # steps: 5 s

SIGNALS = [
    WindowedSine(amplitude=32.04, period=10.0, phase=0.3, start=1.0, stop=3.0),
    Step(amplitude=2.0, start=0.5),
    Ramp(slope=-1.5, start=2.0, stop=4.0),
    Pulse(amplitude=4.0, width=0.1, period=0.3, start=0.3, stop=2.5),
    GaussianNoise(std=0.7, seed=11, sample_time=0.05, mean=0.2, start=0.2),
    TableSignal(times=np.array([0.0, 1.0, 2.5]), samples=np.array([0.0, 3.0, -1.0]), interpolation="previous",
                stop=4.5),
]
EVENTS = [Event(1.5, "scale", 2.0, 2.0), Event(3.2, "override", -5.0, 3.6), Event(4.0, "hold")]


def test_every_signal_kind_survives_its_json_definition() -> None:
    t = np.arange(N + 1) * H
    for signal in SIGNALS:
        text = json.dumps(signal_definition(signal))
        back = signal_from_definition(json.loads(text))
        assert type(back) is type(signal)
        np.testing.assert_array_equal(back.values(t), signal.values(t), err_msg=type(signal).__name__)
    for event in EVENTS:
        assert event_from_definition(json.loads(json.dumps(event_definition(event)))) == event


@pytest.mark.parametrize(
    "definition",
    [{"kind": "wave"}, {"kind": "sine", "amplitude": 1.0}, {"kind": "step", "amplitude": 1.0, "width": 2.0},
     {"kind": "sine", "amplitude": 1.0, "period": -1.0}, ["sine"]],
)
def test_a_bad_signal_definition_is_refused(definition: object) -> None:
    with pytest.raises(ValueError):
        signal_from_definition(definition)


def test_the_fmu_gives_what_the_master_gives(built_fmus: dict[str, Path]) -> None:  # noqa: F811
    expected = InputManipulator(SIGNALS, EVENTS)
    params = SignalSource.encode(SIGNALS, EVENTS)
    with Slave(built_fmus["SignalSource"]) as fmu:
        vr = {name: fmu.variables[name].valueReference for name in params}
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        fmu.fmu.setString(list(vr.values()), list(params.values()))
        fmu.fmu.exitInitializationMode()
        got = [fmu.get("y")]
        for n in range(N):
            assert fmu.do_step(n * H, H) == OK
            got.append(fmu.get("y"))
        assert not fmu.logged(3)
    want = [expected(n * H, None) for n in range(N + 1)]
    assert got == want  # the same code and the same instants: equal, not close
    assert any(v != 0.0 for v in got) and got[-1] == got[400]  # signals act; the hold holds from 4 s


def test_a_bad_definition_is_logged_and_discards_every_step(built_fmus: dict[str, Path]) -> None:  # noqa: F811
    with Slave(built_fmus["SignalSource"]) as fmu:
        fmu.fmu.setupExperiment(startTime=0.0)
        fmu.fmu.enterInitializationMode()
        fmu.fmu.setString([fmu.variables["signals"].valueReference], ['[{"kind": "wave"}]'])
        fmu.fmu.exitInitializationMode()
        assert any("signals refused" in m and "kind" in m for m in fmu.logged(3))
        assert fmu.do_step(0.0, H) == DISCARD
        assert math.isfinite(fmu.get("y"))
