"""Pole report of every loop, and the `groundstation gains` command."""

import argparse

import numpy as np
import pytest

from groundstation.commands import gains as gains_cmd
from groundstation.core.control.gains import PAPER_PUBLISHED, PaperGains
from groundstation.core.control.poles import (
    any_unstable,
    attitude_poles,
    force_observer_poles,
    loop_report,
    position_poles,
    torque_observer_poles,
)


def test_analytic_poles() -> None:
    np.testing.assert_allclose(sorted(position_poles(3, 3), key=np.imag), [-3 - 1j, -3 + 1j])
    np.testing.assert_allclose(sorted(position_poles(1, 1), key=np.imag), [-1 - 1j, -1 + 1j])
    k3, k4, k5 = 40.0, 10.0, 0.02
    a, b, c = k5 + 1, k3 + k4 * k5, k3 * k4
    disc = np.sqrt(complex(b * b - 4 * a * c))
    np.testing.assert_allclose(
        sorted(attitude_poles(k3, k4, k5), key=np.imag),
        sorted([(-b - disc) / (2 * a), (-b + disc) / (2 * a)], key=np.imag),
    )
    assert force_observer_poles(12.0) == (-12.0 + 0j,)
    np.testing.assert_allclose(torque_observer_poles(50.0), [-50.0, -50.0], atol=1e-5)


def test_paper_published_attitude_is_slow() -> None:
    rows = loop_report(PAPER_PUBLISHED)
    att = [r for r in rows if r.loop == "attitude"]
    assert len(att) == 3
    np.testing.assert_allclose(sorted(p.real for p in att[0].poles), [-8.83, -0.138], atol=0.01)
    assert all(any("slow" in w for w in r.warnings) for r in att)
    assert not any_unstable(rows)


def test_defaults_are_clean_and_fast() -> None:
    rows = loop_report(PaperGains())
    assert [r.loop for r in rows].count("position") == 3
    assert all(not r.warnings for r in rows), [r.warnings for r in rows]
    pos = [r for r in rows if r.loop == "position"]
    np.testing.assert_allclose([p.real for r in pos for p in r.poles], -4.0)
    roll = next(r for r in rows if r.loop == "attitude" and r.axis == "roll")
    assert 15.0 < -max(p.real for p in roll.poles) < 25.0  # near −20 rad/s


def test_warnings() -> None:
    bad = PaperGains(k1=(-3.0, 3.0, 3.0), W3=3.0, W0=200.0)
    rows = loop_report(bad)
    x = next(r for r in rows if r.loop == "position" and r.axis == "x")
    assert "unstable" in x.warnings[0] and not x.stable
    fobs = next(r for r in rows if r.loop == "force observer")
    assert any("not faster" in w for w in fobs.warnings)
    tobs = next(r for r in rows if r.loop == "torque observer")
    assert any("too fast" in w for w in tobs.warnings)
    assert any_unstable(rows)


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    gains_cmd.configure(p)
    return p.parse_args(list(argv))


def test_command_prints_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert gains_cmd.run(_args()) == 0
    out = capsys.readouterr().out
    assert "torque observer" in out and "-4.00" in out
    assert gains_cmd.run(_args("--paper-published")) == 0
    assert "slow" in capsys.readouterr().out


def test_command_fails_on_unstable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gains_cmd, "PaperGains", lambda: PaperGains(k3=(-1.0, 40.0, 20.0)))
    assert gains_cmd.run(_args()) == 1
