"""omnirt demo --cpu: where the demo's process set runs."""

from __future__ import annotations

import pytest

from omnirt.demo import choose_cpus


def test_choose_cpus_auto_everyAllowedCpu() -> None:
    """Whichever the clock: with the slaves on the sim's lane, lockstep is faster spread
    (bench/run's lockstep rows)."""
    assert choose_cpus("auto", {0, 2, 3}) == {0, 2, 3}


def test_choose_cpus_allOrOne_asAsked() -> None:
    assert choose_cpus("all", {0, 1}) == {0, 1}
    assert choose_cpus("0", {0, 1}) == {0}


@pytest.mark.parametrize("arg", ["2", "-1", "one", "", "0,1"])
def test_choose_cpus_notAnAllowedCpu_errorNamesOption(arg: str) -> None:
    with pytest.raises(ValueError, match=r"--cpu .*one of the CPUs \[0, 1\]"):
        choose_cpus(arg, {0, 1})
