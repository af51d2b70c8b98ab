"""Fault campaign (issue 10): the master with its embedded router killed and restarted while the
robot drives, in lockstep. Every session drops with it; the slaves forget their setpoints (no
replay), reconnect within 2 s of the router listening again, and run only on the new master's
setpoints (whose sequence restarts at 1)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest

from omnirt import messages as M
from rig import MS
from test_faults_kit import UP_TIMEOUT_S, Commander, FaultRig, Report, master_log_events, slave_log_events, wait_wall


# Its bound is 2 s of wall time from the restart, and the new master's own start (an interpreter and
# its imports) is in it: on a machine shared with other work (xdist's second worker) it measured
# 2.13 s. A real-time bound: run and reported apart (see tests/soak/under-load).
@pytest.mark.realtime
def test_masterWithEmbeddedRouterRestarted_slavesBackWithinTwoSeconds_noStaleSetpoint(tmp_path: Path) -> None:
    with FaultRig(tmp_path, client=False) as rig:
        cfg = rig.cfg
        with Commander(rig, vx=0.5):
            rig.clock.wait_until(rig.clock.now + 600 * MS)
            for st in rig.states:  # a wheel that has just (re)joined may need a few more periods
                st.wait(lambda xs: bool(xs) and xs[-1].mode == M.MODE_RUNNING, UP_TIMEOUT_S, "every wheel running")  # type: ignore[attr-defined]
            # The old master's Status line is read below: have one (600 ms of sim time is only
            # about 150 ms of wall time with the slaves on the sim's lane).
            rig.status.wait(lambda xs: bool(xs), UP_TIMEOUT_S, "a Status from the master")  # type: ignore[attr-defined]
            before = [rig.states[j].last for j in range(len(cfg.wheels))]
            assert all(b is not None and b.mode == M.MODE_RUNNING for b in before)  # type: ignore[attr-defined]
            opens_before = [len(slave_log_events(rig.log(f"slave-{w.number}"), "session open")) for w in cfg.wheels]
            up_before = len(master_log_events(rig.log("master"), " is up"))
            rig.kill("master", signal.SIGKILL)
            wait_wall(lambda: all(slave_log_events(rig.log(f"slave-{w.number}"), "session lost")
                                  for w in cfg.wheels), 30, "every slave to see the link go")
            # The old master's lines: in lockstep it sends setpoint n at start + n periods and
            # Status n at start + n status periods (a member of the barrier misses no period), so
            # stamp - seq * period is a constant of each stream, and another master's differs.
            status_period = (1_000_000_000 // cfg.rates.control_hz) * max(1, cfg.rates.control_hz // cfg.rates.status_hz)
            last_status = rig.status.last
            old_status_line = last_status.stamp_ns - last_status.seq * status_period  # type: ignore[union-attr]
            # The old master's line: in lockstep it sends seq n at start + n periods (a member of
            # the barrier misses no period), so stamp - seq * period is its constant.
            period = 1_000_000_000 // cfg.rates.control_hz
            old_line = [sp.last.stamp_ns - sp.last.seq * period for sp in rig.setpoints]  # type: ignore[attr-defined]
            rig.dep.restart("master", wait_healthy_s=0)  # type: ignore[union-attr]
            t_back, t_back_unix = time.monotonic(), time.time()
            # Samples the old router sent may still be in our session's hands after the kill. Our
            # session hears the new master only on a new link, after the old link's samples are all
            # delivered: so once the new master's first Status is here (off the old master's
            # line; its seq restarts, but this session may reconnect only after it has passed the
            # old one's), what the recorders hold is "before" (plus perhaps a little of "after",
            # which only narrows what the checks below look at).
            rig.status.wait(lambda xs: any(x.stamp_ns - x.seq * status_period != old_status_line  # type: ignore[attr-defined]
                                           for x in xs[-5:]), UP_TIMEOUT_S, "the new master's first Status")
            n_states = [len(st.snapshot()) for st in rig.states]
            n_status = len(rig.status.snapshot())
            wait_wall(lambda: len(master_log_events(rig.log("master"), " is up")) >= up_before + len(cfg.wheels), 30,
                      "the new master to see every wheel")
            rig.status.wait(lambda xs: len(xs) > n_status and xs[-1].wheels_healthy == 0xF, UP_TIMEOUT_S,
                            "all healthy")  # type: ignore[attr-defined]
            rig.clock.wait_until(rig.clock.now + 300 * MS)
        reconnect = []
        for w, k in zip(cfg.wheels, opens_before):
            opens = slave_log_events(rig.log(f"slave-{w.number}"), "session open")[k:]
            assert opens, f"slave {w.number} did not reconnect"
            reconnect.append(max(0.0, opens[0] - t_back))
        seen = [t - t_back_unix for t in master_log_events(rig.log("master"), " is up")[up_before:]]
        assert max(reconnect) <= 2.0 and max(seen) <= 2.0, (reconnect, seen)
        for j, w in enumerate(cfg.wheels):
            after = rig.states[j].snapshot()[n_states[j]:]
            assert after, f"wheel {w.number}: no state after the restart"
            # Judged on the wheel's own report, not on what this recorder heard of the new master
            # (its session reconnects after the slaves', so it misses the new master's first
            # setpoints). The seq ranges of the two masters overlap; their lines do not: the new
            # master began later, so stamp - seq * period is larger for each of its setpoints
            # (more so if it missed periods before joining the barrier). Every setpoint of the old
            # master is stamped at or before old_last; each of the new master's a period or more
            # after it (it starts on the next period boundary). A state stamped t with
            # setpoint_age_ms a counts its setpoint's age from (t - (a+1) ms, t - a ms]: from the
            # setpoint's stamp, or from the wheel's own clock when the stamp is ahead of it.
            sps = rig.setpoints[j].snapshot()
            old_last = max(x.stamp_ns for x in sps if x.stamp_ns - x.seq * period <= old_line[j])  # type: ignore[attr-defined]
            bad = [x for x in after if x.mode == M.MODE_RUNNING  # type: ignore[attr-defined]
                   and x.stamp_ns - x.setpoint_age_ms * 1_000_000 <= old_last + period // 2]  # type: ignore[attr-defined]
            assert not bad, f"wheel {w.number} drove from a setpoint of the old master (last stamped {old_last}): {bad[0]}"
            running = [x for x in after if x.mode == M.MODE_RUNNING]  # type: ignore[attr-defined]
            assert running, f"wheel {w.number} did not run again"
            # Where this recorder did hear the new master's setpoint a running state names, the
            # state's age agrees with that setpoint's stamp.
            new_sps = {x.seq: x for x in sps if x.stamp_ns - x.seq * period > old_line[j]}  # type: ignore[attr-defined]
            checked = 0
            for x in running:
                sp = new_sps.get(x.setpoint_seq)  # type: ignore[attr-defined]
                if sp is not None:
                    fresh_hi = x.stamp_ns - x.setpoint_age_ms * 1_000_000  # type: ignore[attr-defined]
                    # (A setpoint stamped ahead of the wheel's clock counts from the wheel's now:
                    # the wheel may lag the simulator by a tick.)
                    assert fresh_hi - 1_000_000 < sp.stamp_ns <= fresh_hi + period // 2, (x, sp)  # type: ignore[attr-defined]
                    checked += 1
            assert checked, f"wheel {w.number}: no running state on a setpoint this recorder heard"
        Report([]).add(f"master (embedded router) SIGKILL + restart: slaves reconnected "
                       f"{min(reconnect):.2f}-{max(reconnect):.2f} s (wall, from the port listening again); "
                       f"the new master saw every wheel after {min(seen):.2f}-{max(seen):.2f} s; "
                       "wheels ran again only on the new master's setpoints (seq restarted)")
