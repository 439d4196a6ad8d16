"""A change test that fires inside a growing short: the records keep the short's delta."""

from __future__ import annotations

from typing import Any


def _growing_run(model: str, rate_per_s: float, rep: int) -> tuple[Any, Any, list[Any]]:
    """The campaign's growing run: its result, its fault and the faulted wheel's confirmed
    and updated records."""
    from rover_hil.campaign import CampaignConfig, growing_spec
    from rover_hil.runner import simulate_chunk

    spec = growing_spec(CampaignConfig.full(), model, rate_per_s, rep)
    result = simulate_chunk([spec])[0]
    fault = spec.faults[0]
    records = [a for a in result.alerts
               if a.wheel == fault.wheel and a.state.value in ("confirmed", "updated")]
    return result, fault, records


def test_a_growing_short_keeps_its_delta_when_the_change_test_fires_inside_it() -> None:
    """Campaign run growing A 1 %/s, rep 0: the short is confirmed from the comparison with the
    wheel's own start near 10 %, and the change test then fires inside the ramp. Its step fit
    is relative to a baseline that followed an unknown part of the ramp; composed with the
    earlier fall it re-reported the short at 0.17, 0.33 and 0.37 for a true 0.11, 0.22 and
    0.24. Every record from the confirmation on stays within +-0.05 of the truth."""
    from rover_hil.scoring import score_run

    result, fault, records = _growing_run("A", 0.01, 0)
    assert len(records) >= 5
    for a in records:
        truth = fault.ratio_at(a.t)
        assert a.model == "A"
        assert a.ratio is not None and abs(a.ratio - truth) <= 0.05, (a.t, a.ratio, truth)
    assert score_run(result).passed


def test_a_confirmed_short_whose_model_is_still_undecided_keeps_reporting_its_delta() -> None:
    """Campaign run growing A 2 %/s, rep 1: confirmed as A 0.084 from the comparison with the
    wheel's own start while the drive held one operating point, so the model stayed undecided
    (both models fit there). The records passed no delta while undecided: the next one came
    3 s later, at 0.15, and the 5 s checkpoint saw 0.084 for a true 0.15. A choice that keeps
    the confirmed model moves delta as a decided one does."""
    from rover_hil.scoring import score_run

    result, fault, records = _growing_run("A", 0.02, 1)
    assert records and records[0].model == "A"
    for a in records:
        truth = fault.ratio_at(a.t)
        assert a.ratio is not None and abs(a.ratio - truth) <= 0.05, (a.t, a.ratio, truth)
    # A record at least once a second while the short grows by 2 % a second.
    end_s = fault.schedule.onset_s + fault.schedule.ramp_s
    growing = [a.t for a in records if a.t <= end_s]
    assert max(b - a for a, b in zip(growing, growing[1:], strict=False)) <= 1.5
    assert score_run(result).passed
