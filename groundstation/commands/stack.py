"""``groundstation stack MISSION``: the former one-command stack, now an alias of
``groundstation sim MISSION --fly`` (station, SITL with NatNet mocap, companions; the mission flown
once through the station, then everything stops)."""

from __future__ import annotations

import argparse

from groundstation.commands import sim


def configure(p: argparse.ArgumentParser) -> None:
    sim.configure(p)
    p.set_defaults(fly=True)


def run(args: argparse.Namespace) -> int:
    args.fly = True
    return sim.run(args)
