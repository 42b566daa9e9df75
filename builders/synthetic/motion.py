"""Motion: smooth head motion for the camera and verb-driven motion primitives for objects.

All poses are 4x4 ``T_world_from_x`` in metres, world z up (the table plane is z = 0). A primitive
maps normalised time ``s`` in [0, 1] to a rigid transform that is applied to the object's start pose
about its base (or, for tilts and flips, about its centre), so the verb decides the trajectory's shape.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import se3


def ease(s: np.ndarray) -> np.ndarray:
    """Smooth 0 -> 1 profile with zero velocity at both ends (minimum-jerk polynomial)."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def bump(s: np.ndarray) -> np.ndarray:
    """0 -> 1 -> 0 profile, smooth at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return np.sin(np.pi * s) ** 2


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_world_from_camera`` of a camera at ``eye`` looking at ``target``, OpenCV axes, world z up."""
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    return se3(np.stack([r, d, f], axis=1), np.asarray(eye, float))


@dataclass(frozen=True)
class HeadMotion:
    """A seated/standing wearer's head: slow sinusoids (0.1-0.6 Hz, sway and glances) around ``base``.

    A continuous function of time, so the synthetic world can write camera poses at the video's frame times
    and a 1 kHz device trajectory (Aria MPS) of the same motion.
    """

    base: np.ndarray  # (4, 4) T_world_camera at rest
    rot: tuple[np.ndarray, np.ndarray, np.ndarray, float]  # frequencies, phases, weights (3, 3), amplitude (deg)
    trans: tuple[np.ndarray, np.ndarray, np.ndarray, float]  # the same for translation (m)

    @classmethod
    def sample(cls, base: np.ndarray, rng: np.random.Generator, *, rot_deg: float = 3.0,
               trans_cm: float = 2.0) -> HeadMotion:
        """Random motion whose rotation and translation have typical amplitudes ``rot_deg`` and ``trans_cm``."""

        def wave(amp: float):
            return rng.uniform(0.1, 0.6, (3, 3)), rng.uniform(0, 2 * np.pi, (3, 3)), rng.normal(0, 1, (3, 3)), amp

        return cls(np.asarray(base, float), wave(rot_deg), wave(trans_cm / 100.0))

    def poses(self, times: np.ndarray) -> np.ndarray:
        """(F, 4, 4) ``T_world_camera`` (OpenCV axes) at ``times`` (seconds)."""
        t = np.asarray(times, float)[:, None]

        def value(freqs, phase, w, amp) -> np.ndarray:
            sig = sum(w[k] * np.sin(2 * np.pi * freqs[k] * t + phase[k]) for k in range(3))
            return amp * sig / np.sqrt((w**2).sum(0) / 2 + 1e-9)

        delta = se3(Rotation.from_rotvec(np.radians(value(*self.rot))).as_matrix(), value(*self.trans))
        return self.base @ delta


def head_motion(times: np.ndarray, base: np.ndarray, rng: np.random.Generator, *,
                rot_deg: float = 3.0, trans_cm: float = 2.0) -> np.ndarray:
    """Camera poses (F, 4, 4) of a :class:`HeadMotion` sampled from ``rng``, at ``times``."""
    return HeadMotion.sample(base, rng, rot_deg=rot_deg, trans_cm=trans_cm).poses(times)


@dataclass(frozen=True)
class Primitive:
    """A motion primitive's parameters; ``apply(s)`` gives the object's pose relative to its start."""

    verb: str
    translation: np.ndarray  # final displacement, world axes (m)
    axis: np.ndarray  # rotation axis, world axes
    angle: float  # radians, peak or final as the verb says
    lift: float  # peak height of an arc (m)
    pivot: np.ndarray  # rotation pivot in the object's local frame
    cycles: float = 0.0
    radius: float = 0.0

    def offset(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(S, 3) translations and (S,) rotation angles at normalised times ``s``."""
        s = np.atleast_1d(np.asarray(s, float))
        e, b = ease(s), bump(s)
        up = np.array([0.0, 0.0, 1.0])
        v = self.verb
        if v in ("pick up", "lift"):
            tr = e[:, None] * self.translation + e[:, None] * up * self.lift
            return tr, e * self.angle
        if v == "put down":
            return e[:, None] * self.translation - e[:, None] * up * self.lift, e * self.angle
        if v in ("move", "hand over"):
            return e[:, None] * self.translation + b[:, None] * up * self.lift, e * self.angle
        if v in ("push", "pull"):
            return e[:, None] * self.translation, e * self.angle
        if v == "rotate":
            return b[:, None] * up * self.lift, e * self.angle
        if v == "flip":
            return b[:, None] * up * self.lift, e * self.angle
        if v == "pour":
            return b[:, None] * up * self.lift, b * self.angle
        if v == "shake":
            osc = np.sin(2 * np.pi * self.cycles * e) * np.sin(np.pi * s)
            return osc[:, None] * self.translation + b[:, None] * up * self.lift, osc * self.angle
        if v == "stir":
            ph = 2 * np.pi * self.cycles * e
            circ = np.stack([np.cos(ph) - 1, np.sin(ph), 0 * ph], 1) * self.radius * np.sin(np.pi * s)[:, None]
            return circ, b * self.angle
        if v == "open":
            return e[:, None] * self.translation + e[:, None] * up * self.lift, e * self.angle
        raise KeyError(f"no motion primitive for verb {v!r}")

    def poses(self, start: np.ndarray, s: np.ndarray) -> np.ndarray:
        """World poses (S, 4, 4) of the object at normalised times ``s`` from its start pose."""
        tr, ang = self.offset(s)
        R = Rotation.from_rotvec(ang[:, None] * self.axis).as_matrix()
        pivot_w = start[:3, :3] @ self.pivot + start[:3, 3]
        out = np.tile(start, (len(ang), 1, 1))
        out[:, :3, :3] = R @ start[:3, :3]
        out[:, :3, 3] = np.einsum("sij,j->si", R, start[:3, 3] - pivot_w) + pivot_w + tr
        return out


def sample_primitive(verb: str, size: tuple[float, float, float], rng: np.random.Generator, *,
                     height: float = 0.0, direction: np.ndarray | None = None) -> Primitive:
    """Randomised parameters for ``verb`` on an object of ``size`` (w, d, h) lifted by ``height`` now.

    World axes: +x right of the wearer, +y away from the wearer, z up. ``direction`` (world): where the
    object goes (move: a horizontal unit vector) or where its top tilts (flip, pour: horizontal), or the
    sense of a rotation about up (rotate: +/- z); ``rng`` makes the same draws either way.
    """
    prim = _sample_primitive(verb, size, rng, height)
    if direction is None:
        return prim
    d = np.asarray(direction, float)
    if verb == "move":
        return replace(prim, translation=np.linalg.norm(prim.translation) * d)
    if verb == "rotate":
        return replace(prim, angle=float(np.sign(d[2]) * abs(prim.angle)))
    if verb in ("flip", "pour"):
        return replace(prim, axis=np.cross([0.0, 0.0, 1.0], d), angle=abs(prim.angle))
    return prim


def _sample_primitive(verb: str, size: tuple[float, float, float], rng: np.random.Generator,
                      height: float) -> Primitive:
    h = size[2]
    up = np.array([0.0, 0.0, 1.0])
    centre = np.array([0.0, 0.0, h / 2])
    base = np.zeros(3)

    def horiz(angle_range=(0, 2 * np.pi)):
        a = rng.uniform(*angle_range)
        return np.array([np.cos(a), np.sin(a), 0.0])

    def tilt_axis():
        return horiz()

    z = np.zeros(3)
    if verb in ("pick up", "lift"):
        tilt = np.radians(rng.uniform(0, 12)) if verb == "pick up" else 0.0
        toward = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.08, -0.02), 0.0]) if verb == "pick up" else z
        return Primitive(verb, toward, tilt_axis(), tilt, rng.uniform(0.06, 0.14), centre)  # stays in view
    if verb == "put down":
        return Primitive(verb, horiz() * rng.uniform(0.0, 0.06), tilt_axis(), 0.0, height, centre)
    if verb == "move":
        return Primitive(verb, horiz() * rng.uniform(0.12, 0.22), up, np.radians(rng.uniform(-20, 20)),
                         rng.uniform(0.02, 0.05), base)
    if verb == "hand over":
        d = np.array([rng.choice([-1, 1]) * rng.uniform(0.15, 0.25), rng.uniform(0.2, 0.3), 0.0])
        return Primitive(verb, d, up, np.radians(rng.uniform(-30, 30)), rng.uniform(0.08, 0.15), base)
    if verb == "push":
        return Primitive(verb, np.array([rng.uniform(-0.03, 0.03), rng.uniform(0.1, 0.18), 0]), up, 0.0, 0.0, base)
    if verb == "pull":
        return Primitive(verb, np.array([rng.uniform(-0.03, 0.03), -rng.uniform(0.1, 0.16), 0]), up, 0.0, 0.0, base)
    if verb == "rotate":
        return Primitive(verb, z, up, np.radians(rng.choice([-1, 1]) * rng.uniform(60, 150)),
                         rng.uniform(0.0, 0.02), base)
    if verb == "flip":
        return Primitive(verb, z, tilt_axis(), np.pi, max(0.06, 0.8 * h), centre)
    if verb == "pour":
        return Primitive(verb, z, tilt_axis(), np.radians(rng.uniform(70, 110)), rng.uniform(0.0, 0.04), centre)
    if verb == "shake":
        return Primitive(verb, horiz() * rng.uniform(0.02, 0.04), tilt_axis(), np.radians(rng.uniform(5, 15)),
                         rng.uniform(0.0, 0.03), centre, cycles=float(rng.integers(2, 5)))
    if verb == "stir":
        return Primitive(verb, z, tilt_axis(), np.radians(rng.uniform(5, 15)), 0.0, centre,
                         cycles=float(rng.integers(2, 4)), radius=rng.uniform(0.02, 0.035))
    if verb == "open":
        return Primitive(verb, horiz() * rng.uniform(0.1, 0.16), tilt_axis(), np.radians(rng.uniform(20, 50)),
                         rng.uniform(0.08, 0.14), centre)
    raise KeyError(f"no motion primitive for verb {verb!r}")


#: state after the verb, for the rigid-object state machine (held in the hand or resting on the table)
NEXT_STATE = {"pick up": "held", "lift": "held", "put down": "table", "hand over": "gone"}
ALLOWED_WHEN_HELD = ("put down", "pour", "shake", "move", "rotate")
