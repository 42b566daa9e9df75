"""A synthetic egocentric take.

A synthetic egocentric take: a textured room and table, objects, a hand, head motion, and a
sequence of verb-driven manipulations with Ego-Exo4D-style descriptions. Everything is decided by
the seed; :meth:`Take.render_frame` renders any video frame on demand.

World: metres, z up, table top at z = 0, the wearer on the -y side looking at the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from egotraj_builders.synthetic import contact
from egotraj_builders.synthetic import heldout as ho
from egotraj_builders.synthetic import motion as mo
from egotraj_builders.synthetic.render import Body, Frame, Renderer, Texture
from egotraj_builders.synthetic.shapes import CATEGORIES, RIGID_CATEGORIES, _box, _cyl, build_mesh, towel_mesh
from scipy.spatial.transform import Rotation

from egotraj_data.geometry import intrinsics_matrix, se3

PAPER_SCENARIOS = ("Cooking", "Bike Repair", "Health", "Music")
OTHER_SCENARIOS = ("Soccer", "Basketball", "Dance", "Rock Climbing")
HIDDEN = se3(np.eye(3), np.array([0.0, 0.0, -10.0]))  # where the hand waits, far below the floor

TEMPLATES: dict[str, tuple[tuple[str, str], ...]] = {
    "pick up": (("C picks up the {o} from the table with his right hand.", "pick up"),
                ("C picks the {o} up.", "pick up"), ("C grabs the {o} from the table.", "grab")),
    "lift": (("C lifts the {o}.", "lift"), ("C lifts the {o} with his left hand.", "lift"),
             ("C raises the {o}.", "raise")),
    "put down": (("C puts down the {o} on the table.", "put down"), ("C places the {o} on the table.", "place"),
                 ("C sets the {o} down.", "set down")),
    "move": (("C moves the {o} to the {side} of the table.", "move"), ("C shifts the {o} on the table.", "shift")),
    "push": (("C pushes the {o} forward.", "push"), ("C pushes the {o} away from himself.", "push")),
    "pull": (("C pulls the {o} towards himself.", "pull"), ("C drags the {o} closer.", "drag")),
    "rotate": (("C rotates the {o}.", "rotate"), ("C turns the {o} around.", "turn")),
    "flip": (("C flips the {o} over.", "flip"), ("C turns over the {o}.", "turn over")),
    "pour": (("C pours water from the {o}.", "pour"), ("C tilts the {o} to pour.", "tilt")),
    "stir": (("C stirs the soup with the {o}.", "stir"), ("C stirs the bowl with the {o}.", "stir")),
    "shake": (("C shakes the {o}.", "shake"), ("C shakes the {o} in his hand.", "shake")),
    "hand over": (("C hands over the {o} to the man X.", "hand over"), ("C gives the {o} to the woman Y.", "give")),
    "open": (("C opens the lid of the pot.", "open"), ("C removes the lid from the pot.", "remove")),
    "fold": (("C folds the {o}.", "fold"), ("C folds the {o} in half.", "fold")),
}


@dataclass
class Action:
    """One manipulation: ``verb`` (motion primitive), the body it moves, its span and its description."""

    verb: str
    body: str
    object_name: str
    rigid: bool
    start_s: float
    end_s: float
    timestamp: float
    text: str
    verb_lemma: str


@dataclass
class TakeConfig:
    """Parameters of a synthetic take. Sizes in pixels, times in seconds, amplitudes as named."""

    width: int = 448
    height: int = 448
    fps: float = 30.0
    focal_ratio: float = 0.7  # fx = fy = focal_ratio * width
    supersample: int = 2  # colour samples per pixel: 1, 2 (diagonal pair) or 4, 9, ... (a grid)
    actions: int = 2
    spacing_s: float = 5.0
    distractors: tuple[int, int] = (1, 4)
    hand_prob: float = 0.6
    towel_prob: float = 0.2
    head_rot_deg: float = 2.0
    head_trans_cm: float = 1.5
    threads: int = 1
    # grounded descriptions: the words decide the motion's direction ("to the left", "clockwise",
    # "towards himself") for move / rotate / flip / pour; off, those directions are random and the text is
    # silent or (for "move ... to the {side}") uninformative. Off by default, so takes keep their bytes.
    directed: bool = False
    # the verbs an action is drawn from, where the object's category allows one of them (None: all its verbs);
    # model benchmarks use it to weight the motions whose rotation matters
    verbs: tuple[str, ...] | None = None
    # scene family: "tuning" (what every method choice was made on) or "heldout" (another room, clutter and
    # object mix, tilted tables, objects on risers, symmetric objects turned about their axis: see
    # synthetic/heldout.py); held-out scenes are for reporting only
    scene: str = "tuning"
    # the Ego-Exo4D layout's MP4: "mp4v" (lossy, as OpenCV's FFmpeg writes MPEG-4) or "ffv1" (lossless, to measure
    # what the codec costs; synthetic/io.py's Mp4Writer)
    video_codec: str = "mp4v"


@dataclass
class Take:
    """A sampled take: bodies, per-frame world poses, camera poses and the actions."""

    config: TakeConfig
    seed: int
    bodies: list[Body]
    poses: dict[str, np.ndarray]  # body name -> (F, 4, 4) T_world_body per video frame
    camera: np.ndarray  # (F, 4, 4) T_world_camera (OpenCV axes)
    actions: list[Action]
    towel_fold: np.ndarray | None = None  # (F,) fold fraction of the towel, if any
    duration_s: float = 0.0
    head: mo.HeadMotion | None = None  # the camera's motion as a function of time (camera = head.poses(times))
    _renderer: Renderer | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        """Number of video frames."""
        return len(self.camera)

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics of the take's pinhole camera, pixels."""
        c = self.config
        f = c.focal_ratio * c.width
        return intrinsics_matrix(f, f, (c.width - 1) / 2, (c.height - 1) / 2)

    def body(self, name: str) -> Body:
        """The body named ``name``."""
        return next(b for b in self.bodies if b.name == name)

    def instance_table(self) -> list[dict]:
        """One row per body: instance id, names, category, rigidity and whether it is static."""
        return [{"instance_id": b.instance_id, "name": b.name, "category": b.meta.get("category", b.name),
                 "object_name": b.meta.get("object_name", b.name), "rigid": b.rigid,
                 "static": b.meta.get("static", False)} for b in self.bodies]

    def render_frame(self, i: int) -> Frame:
        """Video frame ``i`` through the take's own pinhole camera (:attr:`K`, ``camera[i]``)."""
        if self._renderer is None:
            c = self.config
            self._renderer = Renderer(self.K, c.width, c.height, ss=c.supersample, threads=c.threads)
        return self.render(i, self._renderer, self.camera[i])

    def render(self, i: int, renderer: Renderer, T_world_cam: np.ndarray) -> Frame:
        """The scene at video frame ``i`` seen by ``renderer`` from the camera pose ``T_world_cam``."""
        items = [(b, self.poses[b.name][i]) for b in self.bodies]
        verts = {}
        if self.towel_fold is not None:
            towel = next(b for b in self.bodies if not b.rigid)
            verts[towel.name] = np.asarray(towel_mesh(towel.meta["size"], float(self.towel_fold[i])).vertices)
        return renderer.render(items, T_world_cam, verts)


def _static_bodies(rng: np.random.Generator) -> list[Body]:
    room = _box(4.0, 4.0, 2.6, centre=(0, 0.6, -0.76))
    room.triangles = type(room.triangles)(np.asarray(room.triangles)[:, ::-1])
    table = _box(1.3, 0.9, 0.04, centre=(0, 0.15, -0.04))
    out = [Body.from_mesh("room", 1, room, Texture.random(rng, (2, 6)), meta={"static": True}),
           Body.from_mesh("table", 2, table, Texture.random(rng, (10, 30)), meta={"static": True})]
    for k in range(int(rng.integers(2, 4))):  # books and boxes at the back: structure for registration
        w, d, h = rng.uniform(0.08, 0.2), rng.uniform(0.08, 0.15), rng.uniform(0.05, 0.2)
        c = (rng.uniform(-0.5, 0.5), rng.uniform(0.4, 0.55), 0.0)
        out.append(Body.from_mesh(f"clutter{k}", 3 + k, _box(w, d, h, centre=c), Texture.random(rng, (15, 40)),
                                  meta={"static": True}))
    return out


def _place(rng, occupied: list[tuple[np.ndarray, float]], radius: float) -> np.ndarray:
    for _ in range(200):
        xy = np.array([rng.uniform(-0.28, 0.28), rng.uniform(-0.02, 0.28)])
        if all(np.linalg.norm(xy - c) > radius + r + 0.02 for c, r in occupied):
            occupied.append((xy, radius))
            return xy
    occupied.append((xy, radius))
    return xy


def _pose_on_table(xy: np.ndarray, yaw: float) -> np.ndarray:
    return se3(Rotation.from_euler("z", yaw).as_matrix(), np.array([xy[0], xy[1], 0.0]))


class _Scene:
    """Bodies being placed on the table: ids, initial poses and free table space (one RNG, in call order)."""

    def __init__(self, rng: np.random.Generator, family: str = "tuning"):
        self.rng, self.heldout = rng, family == "heldout"
        self.bodies = ho.static_bodies(rng) if self.heldout else _static_bodies(rng)
        self.next_id = 10
        self.occupied: list[tuple[np.ndarray, float]] = []
        self.init: dict[str, np.ndarray] = {b.name: np.eye(4) for b in self.bodies}

    def add(self, category: str, object_name: str | None = None, *, liftable: bool = False) -> Body:
        """A new object of ``category`` at a free place on the table, at a random yaw.

        ``liftable``: in a held-out scene, the object may rest on a riser (:func:`heldout.riser`).
        """
        rng = self.rng
        mesh, size = build_mesh(category, rng)
        cat = CATEGORIES.get(category)
        name = f"{category}{self.next_id}"
        b = Body.from_mesh(name, self.next_id, mesh, Texture.random(rng, (30, 70)), rigid=cat.rigid if cat else True,
                           meta={"category": category, "size": size[0] if category == "towel" else size,
                                 "dims": size, "object_name": object_name or rng.choice(cat.names)})
        if not b.rigid:
            b.rest_vertices = b.vertices.copy()
        self.next_id += 1
        self.bodies.append(b)
        xy = _place(rng, self.occupied, 0.5 * max(size[0], size[1]))
        self.init[name] = _pose_on_table(xy, rng.uniform(-np.pi, np.pi))
        lifted = ho.riser(rng, xy, size) if liftable and self.heldout else None
        if lifted is not None:
            self.bodies.append(lifted[0])
            self.init[lifted[0].name] = np.eye(4)
            self.init[name][2, 3] = lifted[1]
        return b

    def add_lid(self, pot: Body) -> Body:
        """A lid resting on ``pot``."""
        lid_mesh, lid_size = build_mesh("lid", self.rng)
        lid = Body.from_mesh(f"lid{self.next_id}", self.next_id, lid_mesh, Texture.random(self.rng, (30, 70)),
                             meta={"category": "lid", "dims": lid_size, "object_name": "lid"})
        self.next_id += 1
        self.bodies.append(lid)
        self.init[lid.name] = self.init[pot.name] @ se3(np.eye(3), np.array([0, 0, pot.meta["dims"][2]]))
        return lid

    def add_hand(self) -> Body:
        """The wearer's forearm, hidden below the floor until it grasps something."""
        arm = _cyl(0.035, 0.45, z0=0.0, res=16)
        arm.rotate(Rotation.from_euler("x", -np.radians(110)).as_matrix(), center=(0, 0, 0))
        hand = Body.from_mesh("hand", 250, arm, Texture.random(self.rng, (20, 40)), meta={"category": "hand"})
        hand.texture.base[:] = [0.78, 0.57, 0.45]
        self.bodies.append(hand)
        self.init["hand"] = HIDDEN
        return hand


def sample_take(seed: int, config: TakeConfig | None = None, *, allow_pot: bool = True) -> Take:
    """Sample a take (scene, motions, descriptions) deterministically from ``seed``."""
    cfg = config or TakeConfig()
    if cfg.scene not in ho.SCENES:
        raise ValueError(f"TakeConfig.scene must be one of {ho.SCENES}, got {cfg.scene!r}")
    held = cfg.scene == "heldout"
    rng = np.random.default_rng([seed, 0x5CE7E] if held else seed)  # held-out scenes draw from their own stream
    scene = _Scene(rng, cfg.scene)
    manip: list[Body] = [scene.add(ho.category(rng) if held else rng.choice(RIGID_CATEGORIES), liftable=k == 0)
                         for k in range(max(1, cfg.actions))]
    for _ in range(int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))):
        same = rng.random() < 0.5  # similar objects are where segmentation fails
        scene.add(manip[0].meta["category"] if same else rng.choice(RIGID_CATEGORIES))
    towel = scene.add("towel") if rng.random() < cfg.towel_prob else None
    lid = scene.add_lid(scene.add("pot")) if rng.random() < 0.15 and allow_pot else None
    hand = scene.add_hand() if rng.random() < cfg.hand_prob else None
    duration = 2.5 + cfg.spacing_s * (max(1, cfg.actions) - 1) + 2.5
    F = round(duration * cfg.fps)
    times = np.arange(F) / cfg.fps
    poses = {b.name: np.tile(scene.init[b.name], (F, 1, 1)) for b in scene.bodies}
    fold = np.zeros(F) if towel is not None else None
    base_cam = mo.look_at(np.array([rng.uniform(-0.05, 0.05), -0.38, 0.42]),
                          np.array([rng.uniform(-0.05, 0.05), 0.1, 0.0]))
    head = mo.HeadMotion.sample(base_cam, rng, rot_deg=cfg.head_rot_deg, trans_cm=cfg.head_trans_cm)
    camera = head.poses(times)
    actions: list[Action] = []
    state = {b.name: "table" for b in manip}
    for k in range(max(1, cfg.actions)):
        ts = 2.5 + cfg.spacing_s * k + rng.uniform(-0.2, 0.2)
        dur = rng.uniform(1.2, 2.0)
        start = ts - dur / 2 + rng.uniform(-0.3, 0.3)
        before = dict(state)
        b, verb = _choose_action(rng, k, towel, lid, manip, state, cfg.verbs)
        if held and b.rigid and cfg.verbs is None and before.get(b.name) == "table":
            verb = ho.prefer_rotate(rng, b.meta["category"], verb, CATEGORIES[b.meta["category"]].verbs)
            state[b.name] = mo.NEXT_STATE.get(verb, before[b.name])
        phrase, direction = _direction(np.random.default_rng([seed, 7, k]), verb) if cfg.directed else (None, None)
        _animate(rng, b, verb, times, start, dur, poses, fold, hand, direction, scene.bodies)
        template, lemma = TEMPLATES[verb][int(rng.integers(len(TEMPLATES[verb])))]
        side = "left" if rng.random() < 0.5 else "right"
        if phrase is not None:
            template, lemma = phrase
        text = template.format(o=b.meta["object_name"], side=side)
        actions.append(Action(verb, b.name, b.meta["object_name"], b.rigid, float(start), float(start + dur),
                              float(ts), text, lemma))
    if held:
        ho.tilt(rng, poses)
    return Take(cfg, seed, scene.bodies, poses, camera, actions, fold, duration, head)


def _choose_action(rng, k: int, towel, lid, manip: list[Body], state: dict,
                   only: tuple[str, ...] | None = None) -> tuple[Body, str]:
    """Pick the body and verb of the k-th action.

    Which body the k-th action moves and its verb: the towel or the lid first if there is one, else a
    manipulable object (the held one more likely), with a verb its category and state allow.
    """
    if k == 0 and towel is not None and rng.random() < 0.5 and (only is None or "fold" in only):
        return towel, "fold"
    if k == 0 and lid is not None and (only is None or "open" in only):
        return lid, "open"
    live = [m for m in manip if state[m.name] != "gone"] or manip
    held = [m for m in live if state[m.name] == "held"]
    b = held[0] if held and rng.random() < 0.7 else live[int(rng.integers(len(live)))]
    verbs = CATEGORIES[b.meta["category"]].verbs
    if state[b.name] == "held":
        verbs = tuple(v for v in (*verbs, "put down") if v in mo.ALLOWED_WHEN_HELD)
    if only is not None:
        verbs = tuple(v for v in verbs if v in only) or verbs
    verb = str(rng.choice(verbs))
    state[b.name] = mo.NEXT_STATE.get(verb, state[b.name])
    return b, verb


#: grounded descriptions: per verb, (template, lemma, world direction); a horizontal unit vector is where the
#: object goes (move) or where its top tilts (flip, pour), +/- z the sense of a rotation about up (rotate)
DIRECTED: dict[str, tuple[tuple[str, str, tuple[float, float, float]], ...]] = {
    "move": (("C moves the {o} to the left of the table.", "move", (-1, 0, 0)),
             ("C moves the {o} to the right of the table.", "move", (1, 0, 0)),
             ("C moves the {o} forward on the table.", "move", (0, 1, 0)),
             ("C moves the {o} closer to himself.", "move", (0, -1, 0))),
    "rotate": (("C rotates the {o} clockwise.", "rotate", (0, 0, -1)),
               ("C rotates the {o} counterclockwise.", "rotate", (0, 0, 1))),
    "flip": (("C flips the {o} over to the left.", "flip", (-1, 0, 0)),
             ("C flips the {o} over to the right.", "flip", (1, 0, 0)),
             ("C turns the {o} over towards himself.", "turn over", (0, -1, 0)),
             ("C turns the {o} over away from himself.", "turn over", (0, 1, 0))),
    "pour": (("C tilts the {o} to the left to pour.", "tilt", (-1, 0, 0)),
             ("C tilts the {o} to the right to pour.", "tilt", (1, 0, 0)),
             ("C pours from the {o} towards himself.", "pour", (0, -1, 0)),
             ("C pours from the {o} forward.", "pour", (0, 1, 0))),
}


def _direction(rng, verb: str) -> tuple[tuple[str, str] | None, np.ndarray | None]:
    """A grounded description of ``verb`` and its world direction, or ``(None, None)`` for other verbs."""
    if verb not in DIRECTED:
        return None, None
    template, lemma, d = DIRECTED[verb][int(rng.integers(len(DIRECTED[verb])))]
    d = np.asarray(d, float)
    if verb == "move":  # "to the left" is a direction give or take 25 degrees
        a = np.arctan2(d[1], d[0]) + np.radians(rng.uniform(-25, 25))
        d = np.array([np.cos(a), np.sin(a), 0.0])
    return (template, lemma), d


def _animate(rng, b: Body, verb: str, times, start: float, dur: float, poses: dict, fold, hand,
             direction: np.ndarray | None = None, bodies: list[Body] = ()) -> None:
    """Write the action's motion into ``poses`` (or the towel's ``fold``), and the hand's grasp around it.

    ``direction``: the world direction the description gives (see :data:`DIRECTED`), or None. ``bodies``: the
    scene's, which the motion must not pass through (:mod:`~egotraj_builders.synthetic.contact`).
    """
    end = start + dur
    sel = (times >= start) & (times <= end)
    s = (times[sel] - start) / dur
    after = times > end
    if verb == "fold":
        fold[sel] = mo.ease(s)
        fold[after] = 1.0
    else:
        moved = _free_motion(rng, b, verb, poses, int(np.searchsorted(times, start)), s, sel, direction, bodies)
        poses[b.name][sel], poses[b.name][after] = moved[:-1], moved[-1]
    if hand is not None:
        window = (times >= start - 0.3) & (times <= end + 0.3)
        grasp = _grasp_offset(poses[b.name][int(np.searchsorted(times, start))], b.meta.get("dims", (0.1, 0.1, 0.05)))
        poses["hand"][window] = poses[b.name][window] @ grasp


def _free_motion(rng, b: Body, verb: str, poses: dict, first: int, s: np.ndarray, sel: np.ndarray,
                 direction: np.ndarray | None, bodies: list[Body]) -> np.ndarray:
    """World poses (S + 1, 4, 4) of ``b`` at normalised times ``s`` of the action and at its end.

    Kept above the table and out of other bodies (:mod:`~egotraj_builders.synthetic.contact`): the first of up
    to :data:`contact.TRIES` draws of the verb's primitive that passes through none, else the first of the least
    penetrating draw's :func:`contact.alternatives` that does, else that draw. ``first``: the start frame.
    """
    start_pose = poses[b.name][first].copy()
    frames = np.append(np.flatnonzero(sel), len(sel) - 1)  # the action's frames, then the end pose held
    others, solid = contact.obstacles(bodies, b.name, frames, poses), contact.Solid.of(b)

    def motion(prim):
        moved = contact.above_table(prim.poses(start_pose, np.append(s, 1.0)), b.vertices)
        return moved, contact.penetration(solid, moved, others)

    best = None
    for _ in range(contact.TRIES):
        prim = mo.sample_primitive(verb, b.meta["dims"], rng, height=float(start_pose[2, 3]), direction=direction)
        moved, depth = motion(prim)
        if depth <= contact.TOLERANCE_M:
            return moved
        best = min(best or (depth, moved, prim), (depth, moved, prim), key=lambda c: c[0])
    for other in contact.alternatives(best[2]):
        moved, depth = motion(other)
        if depth <= contact.TOLERANCE_M:
            return moved
    return best[1]


def _grasp_offset(obj_pose: np.ndarray, dims) -> np.ndarray:
    """Object-frame pose of the hand: palm on the wearer's side of the object, arm toward the camera."""
    w, d, h = dims
    world_hand = se3(np.eye(3), obj_pose[:3, 3] + [0.0, -(max(w, d) / 2 + 0.03), 0.6 * h])
    return np.linalg.inv(obj_pose) @ world_hand
