"""The 3D scene: the room from the mission, the team at its mocap poses, the formation preview.

:class:`SceneView` draws the shared scene (``server.scene``: every browser sees it) and
:class:`GizmoSet` the slot gizmos and the leader's goto gizmo of the browser in control
(``client.scene``). The preview's ghosts show either the followers' edited slots around the
leader or, for a leader move, the whole team (the formation flying) at the leader's target, an
arrow from the leader to it. Both only assign
handle properties from a :class:`~groundstation.console.model.Snapshot`; meshes are sent once
(one batched node for all drones, one for the ghosts) and only poses, colours and line points
change afterwards.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from groundstation.bus.api import TeamState
from groundstation.console.mesh import Mesh
from groundstation.console.model import (
    LOOK_COLORS,
    MissionGeometry,
    Snapshot,
    Vec3,
    drone_look,
)

EDITABLE = (TeamState.FLYING, TeamState.PAUSED)
"""Team states in which the station checks formation changes (the gizmos show)."""
MOVABLE = (TeamState.PAUSED,)
"""Team states in which the station checks a leader goto (the plan holds)."""
GREEN = (40, 190, 80)
RED = (225, 45, 45)
GREY = (150, 150, 150)
FENCE = (240, 140, 20)
PAYLOAD = (120, 70, 200)
CABLE = (60, 60, 60)
PAYLOAD_RADIUS = 0.08
LABEL_LIFT = 0.18
LABEL_EVERY = 3
"""Pose frames per label move (the labels follow at a third of the scene rate)."""
TENSION_FULL = 6.0
"""N drawn fully red on a tension-coloured cable."""


def tension_colors(t: np.ndarray) -> np.ndarray:
    """(n, 2, 3) uint8: blue (slack) → red (``TENSION_FULL`` N and more) for each cable."""
    a = np.clip(np.nan_to_num(np.asarray(t, dtype=float), nan=0.0) / TENSION_FULL, 0.0, 1.0)
    rgb = np.stack([40 + 200 * a, 90 * (1 - a) + 40, 220 * (1 - a) + 30], axis=-1)
    return np.repeat(rgb[:, None, :], 2, axis=1).astype(np.uint8)


def box_edges(lo: Vec3, hi: Vec3) -> np.ndarray:
    """(12, 2, 3) the edges of an axis-aligned box."""
    c = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    pairs = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
             (0, 4), (1, 5), (2, 6), (3, 7)]  # fmt: skip
    return np.array([[c[a], c[b]] for a, b in pairs], dtype=np.float32)


def camera_for(geo: MissionGeometry) -> tuple[Vec3, Vec3]:
    """(position, look_at): behind and above the team's start, the formation in view."""
    g = np.array([(0.0, 0.0, 0.0), *geo.formation.values()])
    c = np.asarray(geo.leader_path[0]) + g.mean(axis=0)
    span = float(np.ptp(g[:, :2], axis=0).max()) if len(g) > 1 else 1.0
    d = 2.2 + span
    look = (float(c[0]), float(c[1]), geo.floor_z + 1.0)
    return (look[0] - 0.8 * d, look[1] - d, look[2] + 0.8 * d), look


def polyline(points: np.ndarray) -> np.ndarray:
    """(K-1, 2, 3) segments through ``points`` (K, 3)."""
    p = np.asarray(points, dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1) if len(p) > 1 else np.zeros((0, 2, 3), np.float32)


class SceneView:
    """The shared scene (module docstring)."""

    def __init__(self, scene: Any, mesh: Mesh) -> None:
        self.scene = scene
        self.vertices, self.faces = mesh
        self.revs: dict[str, int] = {}
        self.ids: tuple[int, ...] = ()
        self._static: list[Any] = []
        self.drones: Any = None
        self.labels: dict[int, Any] = {}
        self._label_text: dict[int, str] = {}
        self._colors: np.ndarray | None = None
        self._frames = 0
        self.cables = scene.add_line_segments(
            "/cables", np.zeros((1, 2, 3), np.float32), CABLE, thickness=0.012, visible=False
        )
        self.payload = scene.add_icosphere(
            "/payload", PAYLOAD_RADIUS, PAYLOAD, subdivisions=2, visible=False
        )
        self.estimate = scene.add_icosphere(
            "/estimate/payload", PAYLOAD_RADIUS, (230, 200, 40), opacity=0.5, visible=False
        )
        self.formation = scene.add_frame("/formation", show_axes=False)
        self.arrows = scene.add_arrows(
            "/formation/gammas",
            np.zeros((1, 2, 3), np.float32),
            (90, 90, 220),
            shaft_radius=0.008,
            head_radius=0.025,
            head_length=0.06,
            visible=False,
        )
        self.ghosts: Any = None
        self._ghost_n = 0
        self.ghost_cables = scene.add_line_segments(
            "/ghost/cables", np.zeros((1, 2, 3), np.float32), GREY, thickness=0.01, visible=False
        )
        self.ghost_payload = scene.add_icosphere(
            "/ghost/payload", PAYLOAD_RADIUS, GREY, opacity=0.45, subdivisions=2, visible=False
        )
        self.ghost_label = scene.add_label(
            "/ghost/payload/label", "", position=(0.0, 0.0, -0.12), visible=False
        )
        self.goto_arrow = scene.add_arrows(
            "/formation/goto",
            np.zeros((1, 2, 3), np.float32),
            GREY,
            shaft_radius=0.012,
            head_radius=0.04,
            head_length=0.1,
            visible=False,
        )

    def _changed(self, snap: Snapshot, tag: str, *keys: str) -> bool:
        """Did any of ``keys`` change since ``tag`` last looked?"""
        new = any(self.revs.get(f"{tag}:{k}") != snap.revs[k] for k in keys)
        for k in keys:
            self.revs[f"{tag}:{k}"] = snap.revs[k]
        return new

    def update(self, snap: Snapshot) -> None:
        """Assign what changed since the last call."""
        if self._changed(snap, "room", "mission"):
            self._build_static(snap.geometry)
        ids = snap.geometry.ids if snap.geometry else tuple(sorted(snap.plot_ids))
        if ids != self.ids:
            self._build_team(ids, snap.geometry)
        if self._changed(snap, "poses", "poses"):
            self._poses(snap)
        if self._changed(snap, "looks", "drones", "status"):
            self._looks(snap)
        if self._changed(snap, "preview", "edit", "preview", "drones"):
            self._preview(snap)

    # --- the room -------------------------------------------------------------------------

    def _build_static(self, geo: MissionGeometry | None) -> None:
        for h in self._static:
            h.remove()
        self._static = []
        if geo is None:
            self._static.append(self.scene.add_grid("/room/floor", 10.0, 10.0, cell_size=0.5))
            return
        s = self.scene
        lo, hi = np.array(geo.fence.lo), np.array(geo.fence.hi)
        size, mid = hi - lo, (hi + lo) / 2
        add = self._static.append
        add(s.add_grid("/room/floor", float(size[0]), float(size[1]), cell_size=0.5,
                       position=(float(mid[0]), float(mid[1]), geo.floor_z)))  # fmt: skip
        add(s.add_line_segments("/room/geofence", box_edges(geo.fence.lo, geo.fence.hi), FENCE,
                                thickness=2.0, thickness_units="screen"))  # fmt: skip
        if geo.ceiling_z is not None:
            z = geo.ceiling_z
            add(s.add_box("/room/ceiling", (200, 200, 230), (float(size[0]), float(size[1]), 0.01),
                          opacity=0.15, position=(float(mid[0]), float(mid[1]), z)))  # fmt: skip
        for k, b in enumerate(geo.boxes):
            blo, bhi = np.array(b.lo), np.array(b.hi)
            add(s.add_box(f"/room/obstacle{k}", (110, 110, 120), tuple(bhi - blo),
                          opacity=0.7, position=tuple((blo + bhi) / 2)))  # fmt: skip
            if b.name:
                add(s.add_label(f"/room/obstacle{k}/name", b.name, position=(0, 0, 0)))
        for k, bl in enumerate(geo.blowers):
            blo, bhi = np.array(bl.lo), np.array(bl.hi)
            c = (blo + bhi) / 2
            d = np.asarray(bl.direction, float)
            d = d / max(float(np.linalg.norm(d)), 1e-9) * min(0.25 * max(bl.speed_max, 1.0), 1.0)
            add(s.add_box(f"/room/blower{k}", (80, 180, 230), tuple(bhi - blo), opacity=0.18,
                          position=tuple(c), cast_shadow=False))  # fmt: skip
            wind = np.array([[c - d / 2, c + d / 2]], np.float32)
            add(s.add_arrows(f"/room/blower{k}_wind", wind, (40, 140, 220), shaft_radius=0.02,
                             head_radius=0.05))  # fmt: skip
        add(s.add_line_segments("/room/leader_path", polyline(geo.leader_path), (90, 90, 220),
                                thickness=1.5, thickness_units="screen"))  # fmt: skip

    # --- the team -------------------------------------------------------------------------

    def _build_team(self, ids: tuple[int, ...], geo: MissionGeometry | None) -> None:
        self.ids = ids
        if self.drones is not None:
            self.drones.remove()
        for h in self.labels.values():
            h.remove()
        self.labels, self._label_text, self._colors = {}, {}, None
        n = len(ids)
        if n == 0:
            self.drones = None
            return
        pos = np.zeros((n, 3), np.float32)  # until the first pose: the plan's start slots
        pos[:, 0] = np.arange(n) * 0.5
        if geo is not None:
            start = geo.leader_path[0]
            for k, i in enumerate(ids):
                pos[k] = start + np.asarray(geo.formation.get(i, (0.0, 0.0, 0.0)))
                pos[k, 2] = geo.floor_z
        self.drones = self.scene.add_batched_meshes_simple(
            "/team/drones",
            self.vertices,
            self.faces,
            batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1)),
            batched_positions=pos,
            batched_colors=np.tile(LOOK_COLORS["lost"], (n, 1)),
            lod="off",
        )
        for k, i in enumerate(ids):
            self.labels[i] = self.scene.add_label(
                f"/team/label{i}", str(i), position=tuple(pos[k] + [0, 0, LABEL_LIFT]),
                anchor="bottom-center", font_screen_scale=1.2,
            )  # fmt: skip
            self._label_text[i] = str(i)

    def _poses(self, snap: Snapshot) -> None:
        f = snap.poses
        if f is None or self.drones is None:
            return
        index = {i: k for k, i in enumerate(self.ids)}
        pos = np.array(self.drones.batched_positions, dtype=np.float32, copy=True)
        quat = np.array(self.drones.batched_wxyzs, dtype=np.float32, copy=True)
        for b in f.drones:
            k = index.get(b.id)
            if k is None or not b.valid:
                continue
            pos[k], quat[k] = b.pos, b.quat
        self.drones.batched_positions = pos
        self.drones.batched_wxyzs = quat
        self._frames += 1
        if self._frames % LABEL_EVERY == 0:  # labels need no 30 Hz: a third of the messages
            for i, k in index.items():
                self.labels[i].position = tuple(map(float, pos[k] + [0, 0, LABEL_LIFT]))
        pay = f.payload
        if pay is not None and pay.valid:
            p = np.asarray(pay.pos, np.float32)
            self.payload.position = tuple(map(float, p))
            self.payload.visible = True
            seg = np.stack([pos, np.broadcast_to(p, pos.shape)], axis=1)
            self.cables.points = seg
            est = snap.estimate
            colors = (
                tension_colors(np.array([est.tensions.get(i, 0.0) for i in self.ids]))
                if est is not None
                else np.broadcast_to(np.array(CABLE, np.uint8), seg.shape)
            )
            if not np.array_equal(colors, self.cables.colors):
                self.cables.colors = colors
            self.cables.visible = True
        else:
            self.payload.visible = False
            self.cables.visible = False
        est = snap.estimate
        self.estimate.visible = est is not None
        if est is not None:
            self.estimate.position = est.pos

    def _looks(self, snap: Snapshot) -> None:
        if self.drones is None or snap.drones is None:
            return
        team = snap.status.state if snap.status else None
        by_id = {d.id: d for d in snap.drones.drones}
        colors = np.tile(np.array(LOOK_COLORS["lost"], np.uint8), (len(self.ids), 1))
        for k, i in enumerate(self.ids):
            d = by_id.get(i)
            look = drone_look(d, team) if d is not None else "lost"
            colors[k] = LOOK_COLORS[look]
            text = str(i) if look == "ok" else f"{i} {look}"
            if self._label_text.get(i) != text:
                self.labels[i].text = text
                self._label_text[i] = text
        if self._colors is None or not np.array_equal(colors, self._colors):
            self.drones.batched_colors = colors
            self._colors = colors

    # --- the formation and its preview ----------------------------------------------------

    def _preview(self, snap: Snapshot) -> None:
        lead = snap.leader_ref()
        geo = snap.geometry
        if lead is None or geo is None:
            self.arrows.visible = False
            return
        self.formation.position = lead
        shown = snap.edit.gammas if snap.edit else snap.flying_gammas()
        fol = [i for i in geo.ids if i != geo.leader and i in shown]
        if fol:
            pts = np.array([[(0.0, 0.0, 0.0), shown[i]] for i in fol], np.float32)
            self.arrows.points = pts
            self.arrows.colors = np.tile(np.array((90, 90, 220), np.uint8), (len(fol), 1))
            self.arrows.visible = True
        if snap.goto is not None:
            self._goto_preview(snap, lead, geo)
            return
        self.goto_arrow.visible = False
        if snap.edit is None:
            self._ghosts_visible(False)
            return
        pv = snap.preview if snap.preview is not None and snap.preview.kind == "formation" else None
        dec = pv.decision if pv else None
        stale = pv is None or pv.rev != snap.edit.rev
        color = GREY if stale else (GREEN if dec is not None and dec.accepted else RED)
        gam = {i: tuple(g) for i, g in dec.gammas.items()} if dec is not None else {}
        gam.update({i: g for i, g in snap.edit.gammas.items()} if stale or dec is None else {})
        gam.setdefault(geo.leader, (0.0, 0.0, 0.0))
        ids = [i for i in geo.ids if i in gam]
        local = np.array([gam[i] for i in ids], np.float32)
        self._ghosts(local, color)
        if dec is not None and not stale and dec.payload_pos is not None:
            label = f"payload {dec.payload_pos[2]:.2f} m ({dec.payload_lift:+.2f})"
            self._ghost_payload(local + np.asarray(lead, np.float32), dec, color, label)
        else:
            self._ghost_payload(None)

    def _goto_preview(self, snap: Snapshot, lead: Vec3, geo: MissionGeometry) -> None:
        """The whole team at the leader's target: the formation flying, shifted."""
        g = snap.goto
        assert g is not None
        pv = snap.preview if snap.preview is not None and snap.preview.kind == "goto" else None
        dec = pv.decision if pv else None
        stale = pv is None or pv.rev != g.rev
        color = GREY if stale else (GREEN if dec is not None and dec.accepted else RED)
        gam = snap.flying_gammas()
        if dec is not None and not stale:
            gam = {i: tuple(v) for i, v in dec.gammas.items()}
        gam = {**gam, geo.leader: (0.0, 0.0, 0.0)}
        ids = [i for i in geo.ids if i in gam]
        move = np.subtract(g.target, lead).astype(np.float32)
        local = np.array([gam[i] for i in ids], np.float32) + move
        self._ghosts(local, color)
        self.goto_arrow.points = np.array([[(0.0, 0.0, 0.0), move]], np.float32)
        self.goto_arrow.colors = np.array([color], np.uint8)
        self.goto_arrow.visible = bool(np.linalg.norm(move) > 1e-3)
        if dec is not None and not stale and dec.payload_pos is not None:
            label = (
                f"payload {dec.payload_pos[2]:.2f} m · leader moves {np.linalg.norm(move):.2f} m"
            )
            self._ghost_payload(local + np.asarray(lead, np.float32), dec, color, label)
        else:
            self._ghost_payload(None)

    def _ghosts(self, local: np.ndarray, color: tuple[int, int, int]) -> None:
        """The ghost drones at ``local`` (n, 3) in the leader's frame, all one colour."""
        n = len(local)
        if self.ghosts is None or self._ghost_n != n:
            if self.ghosts is not None:
                self.ghosts.remove()
            self.ghosts = self.scene.add_batched_meshes_simple(
                "/formation/ghosts", self.vertices, self.faces,
                batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (n, 1)),
                batched_positions=local, batched_colors=color, opacity=0.6, lod="off",
                cast_shadow=False, receive_shadow=False,
            )  # fmt: skip
            self._ghost_n = n
        self.ghosts.batched_positions = local
        self.ghosts.batched_colors = np.tile(np.array(color, np.uint8), (n, 1))
        self.ghosts.visible = True

    def _ghost_payload(
        self,
        world: np.ndarray | None,
        dec: Any = None,
        color: tuple[int, int, int] = GREY,
        label: str = "",
    ) -> None:
        """The predicted payload and its cables from the ghosts at ``world`` (None: hidden)."""
        pay = None if dec is None else dec.payload_pos
        if world is None or pay is None:
            self.ghost_cables.visible = False
            self.ghost_payload.visible = False
            self.ghost_label.visible = False
            return
        n = len(world)
        seg = np.stack([world, np.broadcast_to(np.asarray(pay, np.float32), world.shape)], 1)
        self.ghost_cables.points = seg
        self.ghost_cables.colors = (
            tension_colors(np.asarray(dec.tensions[:n], float))
            if len(dec.tensions) >= n
            else np.broadcast_to(np.array(color, np.uint8), seg.shape).copy()
        )
        self.ghost_cables.visible = True
        self.ghost_payload.position = pay
        self.ghost_payload.color = color
        self.ghost_payload.visible = True
        self.ghost_label.text = label
        self.ghost_label.visible = True

    def _ghosts_visible(self, on: bool) -> None:
        if self.ghosts is not None:
            self.ghosts.visible = on
        self.goto_arrow.visible = on
        self.ghost_cables.visible = on
        self.ghost_payload.visible = on
        self.ghost_label.visible = on


GizmoCallback = Callable[[int, Vec3, str], None]
"""(follower id, γ in the leader frame, phase "start" / "update" / "end")."""
LeaderCallback = Callable[[Vec3, str], None]
"""(the leader's target in the world, phase "start" / "update" / "end")."""


class GizmoSet:
    """One translate gizmo per follower's slot, in a frame that rides on the leader's reference.

    A gizmo's position is γ_i itself (local to ``/edit``). While a gizmo is dragged the update
    loop leaves it alone; otherwise it follows the edit (number inputs, undo) or, with no edit
    open, the formation flying now (so cancel snaps it back).

    With ``on_leader`` one more gizmo, ``{prefix}_leader`` in the world frame, sits on the
    leader's reference while the team holds (PAUSED, when the station checks a goto): dragging
    it moves the leader's target (the team's ghosts follow); it follows a jog or the number
    input, and snaps back to the leader on cancel.
    """

    def __init__(
        self,
        scene: Any,
        on_move: GizmoCallback,
        scale: float = 0.35,
        prefix: str = "/edit",
        on_leader: LeaderCallback | None = None,
    ) -> None:
        self.scene = scene
        self.on_move = on_move
        self.on_leader = on_leader
        self.scale = scale
        self.prefix = prefix
        self.frame = scene.add_frame(prefix, show_axes=False)
        self.gizmos: dict[int, viser.TransformControlsHandle] = {}
        self.leader: viser.TransformControlsHandle | None = None
        self._leader_visible: bool | None = None
        self._leader_shown: tuple[float, ...] | None = None
        self.dragging: set[int] = set()
        self._lock = threading.Lock()
        self._followers: tuple[int, ...] = ()
        self._unlock_z: bool | None = None
        self._shown: dict[int, tuple[float, ...]] = {}
        self.enabled = True

    LEADER = -1
    """The key of the leader's gizmo in :attr:`dragging`."""

    def _make(self, drone: int) -> viser.TransformControlsHandle:
        leader = drone == self.LEADER
        name = f"{self.prefix}_leader" if leader else f"{self.prefix}/slot{drone}"
        g = self.scene.add_transform_controls(
            name,
            scale=self.scale * (1.3 if leader else 1.0),
            disable_rotations=True,
            active_axes=(True, True, False),
            depth_test=False,
            line_width=3.0,
        )

        async def moved(event: viser.TransformControlsEvent) -> None:
            # async: viser runs it on its loop in message order (a thread-pool callback may run
            # after the next message moved the handle); it only records, it never blocks
            pos = tuple(float(x) for x in event.target.position)
            with self._lock:
                if event.phase == "start":
                    self.dragging.add(drone)
                elif drone not in self.dragging:
                    return  # not the operator's drag: an echo of a pose the console set
                if event.phase == "end":
                    self.dragging.discard(drone)
            if leader:
                if self.on_leader is not None:
                    self.on_leader((pos[0], pos[1], pos[2]), event.phase)
            else:
                self.on_move(drone, (pos[0], pos[1], pos[2]), event.phase)

        g.on_update(moved)
        return g

    def update(self, snap: Snapshot, enabled: bool) -> None:
        """Follow the snapshot; ``enabled`` False hides the gizmos (an observer)."""
        geo = snap.geometry
        lead = snap.leader_ref()
        followers = tuple(i for i in geo.ids if i != geo.leader) if geo else ()
        if followers != self._followers:
            for g in self.gizmos.values():
                g.remove()
            self.gizmos = {i: self._make(i) for i in followers}
            self._followers = followers
            self._shown.clear()
            self._unlock_z = None
        editable = snap.status is not None and snap.status.state in EDITABLE
        visible = enabled and editable and lead is not None and bool(followers)
        if visible != self.enabled:
            for g in self.gizmos.values():
                g.visible = visible
            self.enabled = visible
        if lead is not None:
            self.frame.position = lead
        if self.on_leader is not None:
            self._update_leader(snap, enabled and lead is not None, lead)
        if snap.unlock_z != self._unlock_z:
            for g in self._all():
                g.active_axes = (True, True, snap.unlock_z)
            self._unlock_z = snap.unlock_z
        target = snap.edit.gammas if snap.edit else snap.flying_gammas()
        with self._lock:
            held = set(self.dragging)
        for i, g in self.gizmos.items():
            if i in held or i not in target:
                continue
            want = tuple(round(float(x), 4) for x in target[i])
            if self._shown.get(i) != want or snap.edit is None:
                cur = tuple(round(float(x), 4) for x in g.position)
                if cur != want:
                    g.position = want
                self._shown[i] = want

    def _all(self) -> list[viser.TransformControlsHandle]:
        return [*self.gizmos.values(), *([self.leader] if self.leader is not None else [])]

    def _update_leader(self, snap: Snapshot, enabled: bool, lead: Vec3 | None) -> None:
        """The leader's gizmo: on the goto edit's target, else on the leader's reference."""
        if self.leader is None and snap.geometry is not None:
            self.leader = self._make(self.LEADER)
            self._leader_visible = None
            self._unlock_z = None
        if self.leader is None:
            return
        movable = snap.status is not None and snap.status.state in MOVABLE
        visible = bool(enabled and movable)
        if visible != self._leader_visible:
            self.leader.visible = visible
            self._leader_visible = visible
        if not visible:  # hidden: no pose messages while the team flies
            self._leader_shown = None
            return
        with self._lock:
            if self.LEADER in self.dragging:
                return
        where = snap.goto.target if snap.goto is not None else lead
        if where is None:
            return
        want = tuple(round(float(x), 4) for x in where)
        if self._leader_shown != want or snap.goto is None:
            cur = tuple(round(float(x), 4) for x in self.leader.position)
            if cur != want:
                self.leader.position = want
            self._leader_shown = want

    def remove(self) -> None:
        for g in self._all():
            g.remove()
        self.frame.remove()
