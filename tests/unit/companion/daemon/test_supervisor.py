"""Failsafe decisions of the daemon, with a virtual clock."""

import itertools
import math

from companion.daemon.supervisor import Inputs, Supervisor

TICK = 0.02


def drive(sup, until_s, t0=0.0, **kw):
    """Tick from t0 to until_s with fixed inputs; return the actions."""
    out = []
    t = t0
    while t < until_s - 1e-9:
        base = dict(connected=True, mode="hold", vehicle_age_s=0.01, target_age_s=0.05)
        base.update(kw)
        out.append((t, sup.tick(Inputs(now_s=t, **base))))
        t += TICK
    return out


def engaged_supervisor():
    sup = Supervisor(target_timeout_s=1.0)
    acts = drive(sup, 1.5)
    assert all(a.send == "zero" for _, a in acts)  # streams before asking for OFFBOARD
    assert [a.request_mode for _, a in acts if a.request_mode] == ["offboard"]
    first_request = next(t for t, a in acts if a.request_mode)
    assert first_request >= 1.2 - 1e-9
    acts = drive(sup, 1.6, t0=1.5, mode="offboard")
    assert sup.phase == "engage" and acts[0][1].event == "engaged"
    assert all(a.send == "guidance" for _, a in acts)
    return sup


def test_prime_then_offboard_then_guidance():
    sup = engaged_supervisor()
    assert math.isclose(sup.engaged_at_s, 1.5)


def test_offboard_retried_then_refused():
    sup = Supervisor(offboard_timeout_s=3.0)
    acts = drive(sup, 6.0)
    requests = [t for t, a in acts if a.request_mode == "offboard"]
    assert len(requests) >= 3 and all(b - a >= 1.0 - 1e-9 for a, b in itertools.pairwise(requests))
    assert sup.outcome == "offboard_refused"
    assert acts[-1][1].finished


def test_target_timeout_holds_and_resumes():
    sup = engaged_supervisor()
    acts = drive(sup, 2.3, t0=1.6, mode="offboard", target_age_s=1.5)
    assert acts[0][1].event.startswith("target_lost")
    zero = [t for t, a in acts if a.send == "zero" and a.request_mode is None]
    holds = [t for t, a in acts if a.request_mode == "hold"]
    assert zero and holds and min(holds) >= 1.6 + 0.5 - 1e-9  # zero velocity first, then hold
    assert all(a.send != "guidance" for _, a in acts)
    # the autopilot is in hold: nothing streamed, nothing requested
    acts = drive(sup, 3.0, t0=2.3, mode="hold", target_age_s=2.5)
    assert all(a.send is None and a.request_mode is None for _, a in acts)
    # data comes back: prime again, then OFFBOARD, then guidance
    acts = drive(sup, 4.4, t0=3.0, mode="hold", target_age_s=0.05)
    assert acts[0][1].event.startswith("target_regained")
    assert any(a.request_mode == "offboard" for _, a in acts)
    acts = drive(sup, 4.5, t0=4.4, mode="offboard")
    assert acts[0][1].event == "re-engaged" and sup.phase == "engage"
    assert math.isclose(sup.engaged_at_s, 1.5)  # the engagement clock keeps running


def test_pilot_override_stops_commanding():
    sup = engaged_supervisor()
    acts = drive(sup, 1.7, t0=1.6, mode="posctl")
    _t, a = acts[0]
    assert a.finished and a.send is None and a.request_mode is None
    assert sup.outcome == "pilot_override:posctl"
    assert all(x.send is None and x.request_mode is None for _, x in acts[1:])


def test_pilot_override_during_target_lost_hold_is_respected():
    sup = engaged_supervisor()
    drive(sup, 2.5, t0=1.6, mode="offboard", target_age_s=3.0)
    acts = drive(sup, 2.6, t0=2.5, mode="land", target_age_s=3.0)
    assert sup.outcome == "pilot_override:land" and acts[0][1].request_mode is None


def test_heartbeat_lost_stops_without_commands():
    sup = engaged_supervisor()
    acts = drive(sup, 1.7, t0=1.6, mode="offboard", connected=False)
    assert sup.outcome == "vehicle_link_lost"
    assert acts[0][1].send is None and acts[0][1].request_mode is None


def test_signal_intercept_and_max_time_end_in_hold():
    for kw, outcome in (({"stop_requested": True}, "stopped_by_signal"),
                        ({"intercepted": True}, "intercepted")):
        sup = engaged_supervisor()
        acts = drive(sup, 1.7, t0=1.6, mode="offboard", **kw)
        assert sup.outcome == outcome
        assert acts[0][1].request_mode == "hold" and acts[0][1].send == "zero"
    sup = Supervisor(max_time_s=2.0)
    drive(sup, 1.5)
    drive(sup, 4.0, t0=1.5, mode="offboard")
    assert sup.outcome == "max_time"
    assert math.isclose(sup.events[-1][0], 3.5, abs_tol=TICK)


def test_target_lost_action_land_after_the_grace():
    sup = engaged_supervisor()
    sup.target_lost_action, sup.target_lost_grace_s = "land", 2.0
    acts = drive(sup, 2.0, t0=1.6, mode="offboard", target_age_s=1.5)  # lost at 1.6
    assert acts[0][1].event.startswith("target_lost")
    acts = drive(sup, 3.5, t0=2.0, mode="hold", target_age_s=2.5)  # holding, in grace
    assert not any(a.finished for _, a in acts)
    acts = drive(sup, 4.0, t0=3.5, mode="hold", target_age_s=4.0)
    done = [(t, a) for t, a in acts if a.finished]
    assert done and done[0][0] >= 1.6 + 2.0 - 1e-9
    assert done[0][1].request_mode == "land" and "land" in done[0][1].event
    assert sup.outcome == "target_lost_land"


def test_target_lost_action_hold_keeps_holding_and_data_in_grace_resumes():
    sup = engaged_supervisor()
    sup.target_lost_grace_s = 1.0  # action hold: the grace changes nothing
    drive(sup, 2.0, t0=1.6, mode="offboard", target_age_s=1.5)
    acts = drive(sup, 6.0, t0=2.0, mode="hold", target_age_s=5.0)
    assert not any(a.finished for _, a in acts) and sup.phase == "target_lost"
    rtl = engaged_supervisor()
    rtl.target_lost_action, rtl.target_lost_grace_s = "rtl", 3.0
    drive(rtl, 2.0, t0=1.6, mode="offboard", target_age_s=1.5)
    acts = drive(rtl, 3.0, t0=2.0, mode="hold", target_age_s=2.0)
    acts = drive(rtl, 3.2, t0=3.0, mode="hold", target_age_s=0.05)  # back within the grace
    assert acts[0][1].event.startswith("target_regained") and rtl.outcome is None
