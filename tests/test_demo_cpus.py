"""omnirt demo --cpu: where the demo's process set runs."""

from __future__ import annotations

import pytest

from omnirt.demo import choose_cpus


def test_choose_cpus_autoLockstep_everyAllowedCpu() -> None:
    """With the slaves on the sim's lane, lockstep is faster spread (bench/run's lockstep rows)."""
    assert choose_cpus("auto", True, {0, 2, 3}) == {0, 2, 3}


def test_choose_cpus_autoRealtime_everyAllowedCpu() -> None:
    assert choose_cpus("auto", False, {0, 2, 3}) == {0, 2, 3}


def test_choose_cpus_allOrOne_asAsked() -> None:
    assert choose_cpus("all", True, {0, 1}) == {0, 1}
    assert choose_cpus("0", True, {0, 1}) == {0}


@pytest.mark.parametrize("arg", ["2", "-1", "one", "", "0,1"])
def test_choose_cpus_notAnAllowedCpu_errorNamesOption(arg: str) -> None:
    with pytest.raises(ValueError, match=r"--cpu .*one of the CPUs \[0, 1\]"):
        choose_cpus(arg, True, {0, 1})
