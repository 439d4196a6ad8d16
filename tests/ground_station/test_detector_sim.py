"""The pipeline on the closed-loop rover twin (``emulator.sim``): coupled wheels, PID, terrain."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.faults import FaultModel, Schedule, ShortCircuitFault
from ground_station.fdi import RoverFdi
from protocols.alerts import AlertKind, AlertRecord, AlertState

sim = pytest.importorskip("emulator.sim")
rover = pytest.importorskip("emulator.rover")

ONSET_S = 6.0
CASES = [None, (2, FaultModel.A, 0.1), (3, FaultModel.B, 0.1)]


@pytest.fixture(scope="module")
def trace():  # type: ignore[no-untyped-def]
    faults = [[] if c is None else [ShortCircuitFault(c[0], c[1], c[2], Schedule(ONSET_S))]
              for c in CASES]
    batch = sim.BatchRoverSim(
        faults=faults,
        environment=[rover.Environment(roughness_nm=0.005) for _ in CASES],
        rng=[np.random.default_rng(40 + k) for k in range(len(CASES))],
    )
    return batch.run(ONSET_S + 3.0, record_every=10)  # 100 Hz telemetry


def _alerts(trace, r: int, seed: int) -> list[AlertRecord]:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    n = trace.t_s.size
    cur = trace.current_a[:, r, :] + 0.005 * rng.standard_normal((n, 4))
    spd = trace.speed_rad_s[:, r, :] + 0.05 * rng.standard_normal((n, 4))
    vol = trace.voltage_v[:, r, :] + 0.01 * rng.standard_normal((n, 4))
    fdi = RoverFdi(f"sim{r}")
    out: list[AlertRecord] = []
    for k in range(n):
        t = float(trace.t_s[k])
        for j in range(4):
            out += fdi.on_sample(t, j + 1, float(cur[k, j]), float(spd[k, j]), float(vol[k, j]))
        out += fdi.on_tick(t)
    return out


@pytest.mark.parametrize("r", range(len(CASES)))
def test_closed_loop_rover(trace, r: int) -> None:  # type: ignore[no-untyped-def]
    records = _alerts(trace, r, seed=r)
    case = CASES[r]
    if case is None:
        assert records == []
        return
    wheel, model, ratio = case
    assert all(rec.kind is AlertKind.SHORT_CIRCUIT and rec.wheel == wheel for rec in records)
    states = [rec.state for rec in records]
    assert states[:2] == [AlertState.SUSPECTED, AlertState.CONFIRMED]
    assert set(states[2:]) <= {AlertState.UPDATED}  # delta re-reported as the estimate moves
    assert ONSET_S <= records[0].t <= ONSET_S + 0.05
    confirmed = records[1]
    assert confirmed.t <= ONSET_S + 1.0
    assert confirmed.model == model.value
    assert confirmed.ratio is not None and abs(confirmed.ratio - ratio) < 0.05
