"""Fault campaign (issue 10): the master with its embedded router killed and restarted while the
robot drives, in lockstep. Every session drops with it; the slaves forget their setpoints (no
replay), reconnect within 2 s of the router listening again, and run only on the new master's
setpoints (whose sequence restarts at 1)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

from omnirt import messages as M
from rig import MS
from test_faults_kit import UP_TIMEOUT_S, Commander, FaultRig, Report, master_log_events, slave_log_events, wait_wall


def test_masterWithEmbeddedRouterRestarted_slavesBackWithinTwoSeconds_noStaleSetpoint(tmp_path: Path) -> None:
    with FaultRig(tmp_path, client=False) as rig:
        cfg = rig.cfg
        with Commander(rig, vx=0.5):
            rig.clock.wait_until(rig.clock.now + 600 * MS)
            for st in rig.states:  # a wheel that has just (re)joined may need a few more periods
                st.wait(lambda xs: bool(xs) and xs[-1].mode == M.MODE_RUNNING, UP_TIMEOUT_S, "every wheel running")  # type: ignore[attr-defined]
            before = [rig.states[j].last for j in range(len(cfg.wheels))]
            assert all(b is not None and b.mode == M.MODE_RUNNING for b in before)  # type: ignore[attr-defined]
            opens_before = [len(slave_log_events(rig.log(f"slave-{w.number}"), "session open")) for w in cfg.wheels]
            up_before = len(master_log_events(rig.log("master"), " is up"))
            rig.kill("master", signal.SIGKILL)
            wait_wall(lambda: all(slave_log_events(rig.log(f"slave-{w.number}"), "session lost")
                                  for w in cfg.wheels), 30, "every slave to see the link go")
            status_seq_before = max(x.seq for x in rig.status.snapshot())  # type: ignore[attr-defined]
            n_sps = [len(sp.snapshot()) for sp in rig.setpoints]
            rig.dep.restart("master", wait_healthy_s=0)  # type: ignore[union-attr]
            t_back, t_back_unix = time.monotonic(), time.time()
            # Samples the old router sent may still be in our session's hands after the kill. Our
            # session hears the new master only on a new link, after the old link's samples are all
            # delivered: so once the new master's first Status is here (its seq starts again),
            # what the recorders hold is "before" (plus perhaps a little of "after", which only
            # narrows what the checks below look at).
            rig.status.wait(lambda xs: any(x.seq < status_seq_before for x in xs[-5:]), UP_TIMEOUT_S,  # type: ignore[attr-defined]
                            "the new master's first Status")
            n_states = [len(st.snapshot()) for st in rig.states]
            seq_before = [max(x.setpoint_seq for x in st.snapshot()) for st in rig.states]  # type: ignore[attr-defined]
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
            # The new master counts its setpoints from 1 again, one per control period, so its
            # own seq reaches the old one after (seq_before - 1) periods: only a state from before
            # then can show the old master's setpoint.
            # The new master's setpoints: where the stream stops being one master's (each next
            # setpoint of one master has the next seq and is one period later; late ones of the
            # old master may come after the snapshot). A new master that began later cannot
            # continue the old one's (seq, stamp) line: that would put its start at the old one's.
            sps = rig.setpoints[j].snapshot()
            period = 1_000_000_000 // cfg.rates.control_hz
            reset = next((i for i in range(max(1, n_sps[j]), len(sps))
                          if not (sps[i].seq == sps[i - 1].seq + 1 and sps[i].stamp_ns == sps[i - 1].stamp_ns + period)),  # type: ignore[attr-defined]
                         len(sps))
            new_sps = sps[reset:]
            assert new_sps, f"wheel {w.number}: no setpoint from the new master"
            first = min(new_sps, key=lambda x: x.seq)  # type: ignore[attr-defined]
            horizon = first.stamp_ns + (seq_before[j] - first.seq) * (1_000_000_000 // cfg.rates.control_hz)  # type: ignore[attr-defined]
            bad = [x for x in after if x.mode == M.MODE_RUNNING and x.setpoint_seq == seq_before[j]  # type: ignore[attr-defined]
                   and x.stamp_ns < horizon]  # type: ignore[attr-defined]
            assert not bad, f"wheel {w.number} drove from the old master's setpoint {seq_before[j]}: {bad[0]}"
            running = [x for x in after if x.mode == M.MODE_RUNNING]  # type: ignore[attr-defined]
            # It runs again on a setpoint the new master sent (seq ranges of the two masters
            # overlap, so the stamp tells: not before the new master's first setpoint).
            top = max(x.seq for x in new_sps)  # type: ignore[attr-defined]
            assert running and running[0].stamp_ns >= first.stamp_ns and first.seq <= running[0].setpoint_seq <= top, (  # type: ignore[attr-defined]
                running[:1], first)
        Report([]).add(f"master (embedded router) SIGKILL + restart: slaves reconnected "
                       f"{min(reconnect):.2f}-{max(reconnect):.2f} s (wall, from the port listening again); "
                       f"the new master saw every wheel after {min(seen):.2f}-{max(seen):.2f} s; "
                       "wheels ran again only on the new master's setpoints (seq restarted)")
