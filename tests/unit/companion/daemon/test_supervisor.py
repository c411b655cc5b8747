"""Failsafe decisions of the daemon, with a virtual clock."""

import itertools
import math

from companion.daemon.supervisor import KEEPALIVE_S, OVERRIDE_CONFIRM_S, Inputs, Supervisor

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


def test_pilot_override_is_confirmed_then_stops_commanding():
    """A foreign mode must last OVERRIDE_CONFIRM_S over two ticks or more: meanwhile no
    guidance, only a zero velocity every KEEPALIVE_S; then hands off."""
    sup = engaged_supervisor()
    acts = drive(sup, 1.6 + OVERRIDE_CONFIRM_S + 0.1, t0=1.6, mode="posctl")
    assert "confirming" in acts[0][1].event and not acts[0][1].finished
    done = [t for t, a in acts if a.finished]
    assert done and done[0] >= 1.6 + OVERRIDE_CONFIRM_S - 1e-9
    before = [a for t, a in acts if t < done[0]]
    assert all(a.send != "guidance" and a.request_mode is None for a in before)
    zeros = [t for t, a in acts if a.send == "zero"]
    assert zeros and all(b - a >= KEEPALIVE_S - 1e-9 for a, b in itertools.pairwise(zeros))
    assert sup.outcome == "pilot_override:posctl"
    last = next(a for t, a in acts if a.finished)
    assert last.send is None and last.request_mode is None
    after = drive(sup, 3.5, t0=3.0, mode="posctl")
    assert all(x.send is None and x.request_mode is None for _, x in after)


def test_one_heartbeat_claiming_hold_is_not_an_override():
    """The mode flips back before the confirmation time: the engagement resumes."""
    sup = engaged_supervisor()
    acts = drive(sup, 2.5, t0=1.6, mode="hold")  # 0.9 s: one heartbeat period at most
    assert not any(a.finished for _, a in acts)
    assert all(a.send != "guidance" for _, a in acts)
    acts = drive(sup, 2.6, t0=2.5, mode="offboard")
    assert "resuming" in acts[0][1].event and sup.outcome is None
    assert all(a.send == "guidance" for _, a in acts[1:]) and sup.phase == "engage"


def test_a_confirmed_hold_ends_with_a_hold_command():
    sup = engaged_supervisor()
    acts = drive(sup, 3.0, t0=1.6, mode="hold")
    done = [a for _, a in acts if a.finished]
    assert done and done[0].request_mode == "hold" and done[0].send == "zero"
    assert sup.outcome == "pilot_override:hold"


def test_a_single_tick_of_a_foreign_mode_never_confirms():
    sup = engaged_supervisor()
    sup.override_confirm_s = 0.0
    a = sup.tick(Inputs(now_s=1.6, connected=True, mode="rtl", vehicle_age_s=0.01,
                        target_age_s=0.05))
    assert not a.finished
    a = sup.tick(Inputs(now_s=1.62, connected=True, mode="rtl", vehicle_age_s=0.01,
                        target_age_s=0.05))
    assert a.finished and sup.outcome == "pilot_override:rtl"


def test_a_stop_while_confirming_waits_for_the_answer():
    sup = engaged_supervisor()
    drive(sup, 1.8, t0=1.6, mode="rtl")
    acts = drive(sup, 2.0, t0=1.8, mode="rtl", stop_requested=True)
    assert not any(a.finished for _, a in acts)  # no hold over a pilot's RTL yet
    acts = drive(sup, 2.1, t0=2.0, mode="offboard", stop_requested=True)  # spoof: it was
    done = [a for _, a in acts if a.finished]
    assert done and done[0].request_mode == "hold" and sup.outcome == "stopped_by_signal"


def test_pilot_override_during_target_lost_hold_is_respected():
    sup = engaged_supervisor()
    drive(sup, 2.5, t0=1.6, mode="offboard", target_age_s=3.0)
    acts = drive(sup, 2.5 + OVERRIDE_CONFIRM_S + 0.1, t0=2.5, mode="land", target_age_s=3.0)
    assert sup.outcome == "pilot_override:land"
    assert all(a.request_mode is None for _, a in acts)


def test_no_target_data_warns_then_takes_the_lost_action():
    sup = Supervisor.for_link(1.0, 4.0, "hold", 60.0)
    assert sup.no_target_timeout_s == 5.0
    acts = drive(sup, 6.0, target_age_s=math.inf)
    events = [(t, a.event) for t, a in acts if a.event]
    assert events[0][1].startswith("waiting for target data") and events[0][0] >= 1.0 - 1e-9
    done = [(t, a) for t, a in acts if a.finished]
    assert done and done[0][0] >= 5.0 - 1e-9 and done[0][0] < 5.0 + 2 * TICK
    t_done, a = done[0]
    assert a.send == "zero" and a.request_mode == "hold" and "no target data" in a.event
    assert sup.outcome == "no_target"
    assert all(a.request_mode is None for t, a in acts if t < t_done)  # never offboard
    rtl = Supervisor.for_link(1.0, 2.0, "rtl", 60.0)
    acts = drive(rtl, 4.0, target_age_s=math.inf)
    assert next(a for _, a in acts if a.finished).request_mode == "rtl"


def test_target_data_arriving_in_time_cancels_the_no_target_timeout():
    sup = Supervisor.for_link(1.0, 4.0, "hold", 60.0)
    drive(sup, 3.0, target_age_s=math.inf)
    acts = drive(sup, 8.0, t0=3.0, target_age_s=0.05)
    assert not any(a.finished for _, a in acts) and sup.outcome is None
    assert any(a.request_mode == "offboard" for _, a in acts)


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


def test_target_lost_again_while_re_priming_is_the_target_lost_failsafe():
    """Before, a target lost again during the re-prime streamed zero setpoints for
    ever: now it is the target-lost phase, whose grace ends in target_lost_action."""
    sup = engaged_supervisor()
    sup.target_lost_action, sup.target_lost_grace_s = "land", 2.0
    drive(sup, 2.0, t0=1.6, mode="offboard", target_age_s=1.5)  # lost
    acts = drive(sup, 2.1, t0=2.0, mode="hold", target_age_s=0.05)  # back: re-prime
    assert acts[0][1].event.startswith("target_regained") and sup.phase == "prime"
    acts = drive(sup, 2.2, t0=2.1, mode="hold", target_age_s=1.5)  # lost again
    assert acts[0][1].event.startswith("target_lost") and sup.phase == "target_lost"
    acts = drive(sup, 5.0, t0=2.2, mode="hold", target_age_s=3.0)
    assert sup.outcome == "target_lost_land"
