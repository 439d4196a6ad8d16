"""The per-rover pipeline: isolation, telemetry loss, corruption, snapshots, replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import synth

from emulator.faults import FaultModel
from ground_station.detector import ShortModel, WheelStatus
from ground_station.errors import WheelError
from ground_station.fdi import RoverFdi
from protocols.alerts import AlertKind, AlertRecord, AlertState

PACKAGE = Path(__file__).resolve().parents[2] / "ground_station"


def _rover(faulty_wheel: int | None, seed: int, duration_s: float = 12.0,
           onset_s: float = 6.0, model: FaultModel = FaultModel.A) -> synth.Telemetry:
    scs = [synth.WheelScenario(roughness_rel=0.15, load_steps=((3.0, 0.26),)) for _ in range(4)]
    if faulty_wheel is not None:
        scs[faulty_wheel - 1] = synth.WheelScenario(
            roughness_rel=0.15, load_steps=((3.0, 0.26),), fault_model=model, fault_ratio=0.1,
            fault_onset_s=onset_s)
    return synth.simulate(scs, duration_s, np.random.default_rng(seed), common_roughness=0.6)


def _replay(tel: synth.Telemetry, fdi: RoverFdi,
            silent: dict[int, tuple[float, float]] | None = None) -> list[AlertRecord]:
    out: list[AlertRecord] = []
    for k in range(tel.t_s.size):
        t = float(tel.t_s[k])
        for j in range(4):
            window = (silent or {}).get(j + 1)
            if window is not None and window[0] <= t < window[1]:
                continue
            out += fdi.on_sample(t, j + 1, float(tel.current_a[k, j]),
                                 float(tel.speed_rad_s[k, j]), float(tel.voltage_v[k, j]))
        out += fdi.on_tick(t)
    return out


@pytest.mark.parametrize("model", [FaultModel.A, FaultModel.B])
def test_short_is_isolated_to_its_wheel_with_model_and_ratio(model: FaultModel) -> None:
    records = _replay(_rover(3, seed=4, model=model), RoverFdi("rv"))
    shorts = [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT]
    assert {r.wheel for r in shorts} == {3}
    states = [r.state for r in shorts]
    assert states[:2] == [AlertState.SUSPECTED, AlertState.CONFIRMED]
    assert set(states[2:]) <= {AlertState.UPDATED}  # delta re-reported as the estimate moves
    suspected, confirmed = shorts
    assert 6.0 <= suspected.t <= 6.05
    assert confirmed.t <= 7.0
    assert confirmed.model == model.value
    assert confirmed.ratio is not None and abs(confirmed.ratio - 0.1) < 0.05
    assert [r.seq for r in records] == list(range(len(records)))
    assert all(r.rover == "rv" for r in records)


def test_silent_wheel_is_telemetry_lost_never_short() -> None:
    tel = _rover(None, seed=5, duration_s=14.0)
    records = _replay(tel, RoverFdi("rv"), silent={2: (5.0, 9.0)})
    assert all(r.kind is AlertKind.TELEMETRY_LOST for r in records)
    lost = [(r.state, round(r.t, 2), r.wheel) for r in records]
    assert lost == [(AlertState.SUSPECTED, 5.3, 2), (AlertState.CONFIRMED, 6.0, 2),
                    (AlertState.CLEARED, 9.0, 2)]


def test_short_present_on_resumption_is_still_found() -> None:
    tel = _rover(1, seed=6, duration_s=12.0, onset_s=7.0)
    records = _replay(tel, RoverFdi("rv"), silent={1: (5.0, 8.0)})
    shorts = [r for r in records if r.kind is AlertKind.SHORT_CIRCUIT]
    assert shorts and shorts[0].wheel == 1 and 8.0 <= shorts[0].t <= 8.2


def test_replay_gives_exactly_the_same_alerts() -> None:
    tel = _rover(4, seed=7)
    assert _replay(tel, RoverFdi("rv")) == _replay(tel, RoverFdi("rv"))


def test_corruption_alerts_only_when_sustained() -> None:
    fdi = RoverFdi("rv")
    out: list[AlertRecord] = []
    for k in range(1400):  # 14 s of 100 Hz frames on wheel 1
        t = k * 0.01
        out += fdi.on_sample(t, 1, 0.45, 14.0, 0.45 * 4.0 + 0.35 * 14.0)
        if k % 50 == 0:
            out += fdi.on_corrupt(t, 1)  # 2 % sporadic: no alert
        if 400 <= k < 600 and k % 5 == 0:
            out += fdi.on_corrupt(t, 1, 2)  # 40 frames/s for 2 s
        out += fdi.on_tick(t)
    corrupt = [(r.state, r.wheel) for r in out if r.kind is AlertKind.TELEMETRY_CORRUPT]
    assert corrupt == [(AlertState.SUSPECTED, 1), (AlertState.CONFIRMED, 1),
                       (AlertState.CLEARED, 1)]
    assert not [r for r in out if r.kind is AlertKind.SHORT_CIRCUIT]
    assert fdi.on_corrupt(14.0, None, 50)[0].wheel is None  # unattributable: rover level


def test_snapshot_and_stale_frames() -> None:
    fdi = RoverFdi("rv")
    snap = fdi.snapshot()
    assert snap.t_s is None and snap.wheel(2).status is None and snap.wheel(2).frames == 0
    for k in range(400):
        fdi.on_sample(k * 0.01, 2, 0.45, 14.0, 0.45 * 4.0 + 0.35 * 14.0)
    fdi.on_sample(1.0, 2, 9.0, 0.0, 0.0)  # 3 s late: stale, dropped
    fdi.on_sample(3.95, 2, 0.45, 14.0, 0.45 * 4.0 + 0.35 * 14.0)  # slightly late: used
    w2 = fdi.snapshot().wheel(2)
    assert w2.t_s == pytest.approx(3.99) and w2.stale_frames == 1 and w2.frames == 401
    assert w2.status is WheelStatus.HEALTHY and w2.current_a == 0.45
    assert w2.short_state is None and w2.lost_state is None and w2.model is None
    with pytest.raises(WheelError):
        fdi.on_sample(0.0, 5, 0.0, 0.0, 0.0)
    with pytest.raises(WheelError):
        fdi.snapshot().wheel(7)
    assert ShortModel.A.value == "A"


