"""The 256-bin trajectory tokenizer (numpy only): 6-D poses <-> integer bins <-> LLM vocabulary ids.

Each of the 6 dimensions (x, y, z and three rotation numbers) is cut into ``n_bins`` uniform
intervals between that dimension's bounds; bounds come from training statistics (quantiles, 1st/99th
by default), are stored with the tokenizer and serialised to JSON. ``encode`` maps a value to the
interval it falls in (values outside the bounds are clipped to the end bins, and counted);
``decode`` maps an id to its interval's centre, so ``|decode(encode(x)) - x| <= half a bin`` for every
in-range ``x``. Binning is arithmetic (no search): the edges are uniform.

Worked example: bounds [-1, 1], 256 bins, width 2/256 = 0.0078125. ``x = 0.1`` lies in interval
``floor((0.1 + 1) / 0.0078125) = 140``; its centre is ``-1 + 140.5 * 0.0078125 = 0.09766``.

Unlike the official release, encode and decode share one bin definition and no per-sample ground-truth
scale is used; unlike OpenVLA, trajectory tokens are *added* to the LLM vocabulary (``add_to``)
instead of overwriting its last 256 ids.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egotraj_data.conventions import RotationRepr
from egotraj_data.geometry import pose_6d, split_pose_6d

DIM_NAMES = ("x", "y", "z", "r0", "r1", "r2")
FORMAT = "egotraj-trajectory-tokenizer"
_CHUNK = 8192  # rows per chunk in encode/decode (8192 x 6 float64 = 384 KiB)


@dataclass(frozen=True)
class SpecialTokens:
    """Strings of the non-bin trajectory tokens."""

    begin: str = "<traj_begin>"
    end: str = "<traj_end>"
    sep: str = "<traj_sep>"


@dataclass
class ParsedTrajectory:
    """Result of :meth:`TrajectoryTokenizer.parse`: the trajectory, or why there is none."""

    trajectory: np.ndarray | None
    ok: bool
    reason: str = ""


class TrajectoryTokenizer:
    """Uniform per-dimension binning of (T, 6) trajectories, with LLM vocabulary glue.

    Args:
        n_bins: number of intervals per dimension (ids in ``[0, n_bins)``).
        quantiles: lower and upper quantile of the training values used as bounds by :meth:`fit`.
        rotation: how columns 3:6 express rotation, ``"rpy"`` (paper) or ``"rotvec"`` (release).
        use_sep: put ``<traj_sep>`` between steps in token sequences (costs T-1 tokens).
        bounds: (6, 2) ``[low, high]`` per dimension, if already known (e.g. from ``stats.json``).
    """

    def __init__(self, n_bins: int = 256, *, quantiles: tuple[float, float] = (0.01, 0.99),
                 rotation: str = "rpy", use_sep: bool = False, bounds: np.ndarray | None = None):
        if not isinstance(n_bins, (int, np.integer)) or n_bins < 2:
            raise ValueError(f"n_bins must be an int >= 2, got {n_bins!r}")
        lo_q, hi_q = quantiles
        if not 0.0 <= lo_q < hi_q <= 1.0:
            raise ValueError(f"quantiles must satisfy 0 <= low < high <= 1, got {quantiles}")
        self.n_bins = int(n_bins)
        self.quantiles = (float(lo_q), float(hi_q))
        self.rotation = RotationRepr(rotation).value
        self.use_sep = bool(use_sep)
        self.special = SpecialTokens()
        self.n_clipped = 0
        self._bounds: np.ndarray | None = None
        self._vocab_ids: np.ndarray | None = None  # bin -> LLM id
        self._special_ids: dict[str, int] = {}
        if bounds is not None:
            self.set_bounds(bounds)

    # ------------------------------------------------------------------------------------ bounds
    @property
    def bounds(self) -> np.ndarray:
        """(6, 2) array of ``[low, high]`` per dimension."""
        if self._bounds is None:
            raise RuntimeError("tokenizer has no bounds: call fit(trajectories) or pass bounds=")
        return self._bounds.copy()

    def set_bounds(self, bounds: np.ndarray) -> TrajectoryTokenizer:
        """Set the (6, 2) per-dimension ``[low, high]`` bin bounds; returns self."""
        b = np.asarray(bounds, dtype=np.float64)
        if b.shape != (6, 2) or not np.all(np.isfinite(b)):
            raise ValueError(f"bounds must be a finite (6, 2) array, got shape {b.shape}")
        if np.any(b[:, 1] <= b[:, 0]):
            bad = [DIM_NAMES[i] for i in np.flatnonzero(b[:, 1] <= b[:, 0])]
            raise ValueError(f"bounds must have high > low in every dimension; not so for {bad}")
        self._bounds = b
        self._lo = b[:, 0].copy()
        self._width = (b[:, 1] - b[:, 0]) / self.n_bins
        self._scale = 1.0 / self._width
        return self

    def fit(self, trajectories) -> TrajectoryTokenizer:
        """Set the bounds from training trajectories: (N, T, 6), (T, 6), or a list of (T_i, 6) arrays.

        The bounds are the configured quantiles of all steps of all trajectories, per dimension.
        A dimension with no spread (e.g. all zeros) gets a symmetric ±1e-6 interval around its value.
        """
        flat = _stack_rows(trajectories)
        lo, hi = np.quantile(flat, self.quantiles, axis=0)
        flat_dims = hi - lo < 1e-9
        lo[flat_dims] -= 1e-6
        hi[flat_dims] += 1e-6
        return self.set_bounds(np.stack([lo, hi], axis=1))

    @property
    def bin_width(self) -> np.ndarray:
        """(6,) width of one bin per dimension (half of it is the worst in-range round-trip error)."""
        self.bounds  # noqa: B018  raises if unfitted
        return self._width.copy()

    # -------------------------------------------------------------------------------- encode/decode
    def encode(self, traj: np.ndarray) -> np.ndarray:
        """Values (..., 6) -> bin ids (..., 6) in ``[0, n_bins)``, int32.

        ``id = floor((x - low) / width)``, clipped into ``[0, n_bins - 1]``: out-of-range values go to
        the end bins and their count is left in :attr:`n_clipped` (for this call). NaN raises.
        """
        self.bounds  # noqa: B018  raises if unfitted
        x = np.asarray(traj)
        if x.shape[-1:] != (6,):
            raise ValueError(f"trajectory must have shape (..., 6), got {x.shape}")
        flat = x.reshape(-1, 6)
        out = np.empty(flat.shape, dtype=np.int32)
        n = self.n_bins
        clipped = 0
        scratch = np.empty((min(len(flat), _CHUNK), 6))
        # Chunks that stay in cache: big temporaries cost more in page faults than in arithmetic.
        for i in range(0, len(flat), _CHUNK):
            src = flat[i : i + _CHUNK]
            y = scratch[: len(src)]
            np.subtract(src, self._lo, out=y)
            y *= self._scale
            lo, hi = y.min(initial=0.0), y.max(initial=0.0)  # NaN propagates through both
            if np.isnan(lo) or np.isnan(hi):
                raise ValueError("trajectory contains NaN")
            if lo < 0 or hi >= n:
                clipped += int(np.count_nonzero(y < 0) + np.count_nonzero(y > n))
                np.clip(y, 0, n - 1, out=y)
            np.copyto(out[i : i + _CHUNK], y, casting="unsafe")  # truncation = floor for y >= 0
        self.n_clipped = clipped
        return out.reshape(x.shape)

    def decode(self, ids: np.ndarray) -> np.ndarray:
        """Bin ids (..., 6) -> values (..., 6) at the bins' centres, ``low + (id + 1/2) width`` (float64)."""
        self.bounds  # noqa: B018
        i = np.asarray(ids)
        if i.shape[-1:] != (6,):
            raise ValueError(f"ids must have shape (..., 6), got {i.shape}")
        if i.size and (i.min() < 0 or i.max() >= self.n_bins):
            raise ValueError(f"ids must lie in [0, {self.n_bins}), got range [{i.min()}, {i.max()}]")
        flat = i.reshape(-1, 6)
        out = np.empty(flat.shape)
        offset = self._lo + 0.5 * self._width
        for k in range(0, len(flat), _CHUNK):
            o = out[k : k + _CHUNK]
            np.multiply(flat[k : k + _CHUNK], self._width, out=o)
            o += offset
        return out.reshape(i.shape)

    # ------------------------------------------------------------------------------ pose <-> 6-D
    def to_6d(self, positions: np.ndarray, rotvecs: np.ndarray) -> np.ndarray:
        """(T, 3) positions (m) and rotation vectors -> (T, 6) in this tokenizer's rotation form."""
        return pose_6d(positions, rotvecs, self.rotation)

    def from_6d(self, traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, 6) -> ``(positions, rotvecs)``."""
        return split_pose_6d(traj, self.rotation)

    # ------------------------------------------------------------------------------- vocabulary
    @property
    def token_strings(self) -> list[str]:
        """Every token this tokenizer adds: ``<traj_0>``..``<traj_{n-1}>``, then begin, end, sep."""
        return [f"<traj_{i}>" for i in range(self.n_bins)] + [
            self.special.begin, self.special.end, self.special.sep]

    def add_to(self, hf_tokenizer) -> dict[str, object]:
        """Add the trajectory tokens to a Hugging Face tokenizer as new tokens; return their ids.

        Idempotent: tokens already present keep their ids. Raises if any of them would coincide with
        an existing special or control token. Resize the model's embeddings afterwards
        (``model.resize_token_embeddings(len(hf_tokenizer))``), before building the optimiser.

        Returns:
            ``{"bins": (n_bins,) int array, "begin": id, "end": id, "sep": id, "range": (first, stop) or None}``;
            ``range`` is the half-open id range ``[first, first + n_bins)`` when the bin ids are contiguous.
        """
        from tokenizers import AddedToken

        toks = self.token_strings
        taken = set(getattr(hf_tokenizer, "all_special_tokens", []))
        clash = [t for t in toks if t in taken]
        if clash:
            raise ValueError(f"trajectory tokens clash with special tokens of the tokenizer: {clash[:5]}")
        hf_tokenizer.add_tokens([AddedToken(t, single_word=False, normalized=False) for t in toks])
        ids = np.asarray(hf_tokenizer.convert_tokens_to_ids(toks), dtype=np.int64)
        special_ids = {getattr(hf_tokenizer, n, None) for n in ("pad_token_id", "eos_token_id", "bos_token_id",
                                                                  "unk_token_id")}
        bad = sorted({int(i) for i in ids} & {i for i in special_ids if i is not None})
        if bad or len(set(ids.tolist())) != len(ids):
            raise ValueError(f"trajectory tokens did not get fresh ids (collisions: {bad})")
        self._vocab_ids = ids[: self.n_bins]
        nb = self.n_bins
        self._special_ids = {"begin": int(ids[nb]), "end": int(ids[nb + 1]), "sep": int(ids[nb + 2])}
        self._lookup = {int(v): k for k, v in enumerate(self._vocab_ids)}
        contiguous = bool(np.all(np.diff(self._vocab_ids) == 1))
        first = int(self._vocab_ids[0])
        return {"bins": self._vocab_ids.copy(), **self._special_ids,
                "range": (first, first + nb) if contiguous else None}

    def _need_vocab(self) -> None:
        if self._vocab_ids is None:
            raise RuntimeError("call add_to(hf_tokenizer) before mapping to vocabulary ids")

    def to_vocab_ids(self, traj: np.ndarray, *, with_special: bool = True) -> list[int]:
        """(T, 6) trajectory -> LLM ids: ``<traj_begin>`` + T×6 bin tokens (+ seps) + ``<traj_end>``."""
        self._need_vocab()
        bins = self.encode(np.asarray(traj).reshape(-1, 6))
        out: list[int] = [self._special_ids["begin"]] if with_special else []
        for t, row in enumerate(self._vocab_ids[bins]):
            if self.use_sep and t:
                out.append(self._special_ids["sep"])
            out.extend(int(v) for v in row)
        if with_special:
            out.append(self._special_ids["end"])
        return out

    def allowed_next(self, generated, max_steps: int, eos_id: int) -> list[int]:
        """The ids the grammar ``<traj_begin> (6 bins [sep])^T <traj_end> EOS`` allows after ``generated``.

        ``1 <= T <= max_steps``; after EOS only EOS (padding). Used to constrain generation so that every
        output parses (``prefix_allowed_tokens_fn`` in transformers' ``generate``).
        """
        self._need_vocab()
        b, e, s = self._special_ids["begin"], self._special_ids["end"], self._special_ids["sep"]
        seq = [int(i) for i in generated]
        if not seq:
            return [b]
        if seq[-1] in (e, eos_id):
            return [eos_id]
        n = sum(1 for t in seq[1:] if t != s)  # bin tokens so far
        bins = self._vocab_ids.tolist()
        if n % 6:
            return bins
        steps = n // 6
        if steps == 0:
            return bins
        more = steps < max_steps
        if self.use_sep and more and seq[-1] != s:
            return [e, s]
        return ([e] if seq[-1] != s else []) + (bins if more else [])

    def parse(self, ids, *, require_end: bool = True) -> ParsedTrajectory:
        """Generated LLM ids -> trajectory. Malformed output is reported, not guessed at.

        Reads after the first ``<traj_begin>`` (or from the start if there is none) up to
        ``<traj_end>``; separators are skipped. Fails on a missing end token (when required), a
        non-trajectory token inside, zero steps, or a count of bin tokens that is not a multiple of 6.
        """
        self._need_vocab()
        seq = [int(i) for i in np.asarray(ids).ravel()]
        b, e, s = self._special_ids["begin"], self._special_ids["end"], self._special_ids["sep"]
        if b in seq:
            seq = seq[seq.index(b) + 1:]
        if e in seq:
            seq = seq[: seq.index(e)]
        elif require_end:
            return ParsedTrajectory(None, False, "missing <traj_end>")
        bins = []
        for tok in seq:
            if tok == s:
                continue
            if tok not in self._lookup:
                return ParsedTrajectory(None, False, f"non-trajectory token id {tok} inside the trajectory")
            bins.append(self._lookup[tok])
        if not bins:
            return ParsedTrajectory(None, False, "no trajectory tokens")
        if len(bins) % 6:
            return ParsedTrajectory(None, False, f"{len(bins)} bin tokens is not a multiple of 6 (wrong arity)")
        return ParsedTrajectory(self.decode(np.array(bins).reshape(-1, 6)), True)

    # -------------------------------------------------------------------------------- save/load
    def to_dict(self) -> dict:
        """The tokenizer's settings and bounds as a JSON-able dict."""
        return {"format": FORMAT, "version": 1, "n_bins": self.n_bins, "quantiles": list(self.quantiles),
                "rotation": self.rotation, "use_sep": self.use_sep, "dims": list(DIM_NAMES),
                "bounds": None if self._bounds is None else self._bounds.tolist(),
                "tokens": {"bin_template": "<traj_{i}>", "begin": self.special.begin,
                           "end": self.special.end, "sep": self.special.sep}}

    def save(self, path: str | os.PathLike) -> None:
        """Write the tokenizer (bounds included) as JSON, atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2))
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrajectoryTokenizer:
        """Read a tokenizer written by :meth:`save`."""
        d = json.loads(Path(path).read_text())
        if d.get("format") != FORMAT:
            raise ValueError(f"{path}: not an EgoTraj trajectory tokenizer (format={d.get('format')!r})")
        return cls(d["n_bins"], quantiles=tuple(d["quantiles"]), rotation=d["rotation"],
                   use_sep=d.get("use_sep", False), bounds=d["bounds"])

    def __repr__(self) -> str:
        fitted = "unfitted" if self._bounds is None else "fitted"
        return f"TrajectoryTokenizer(n_bins={self.n_bins}, rotation={self.rotation!r}, {fitted})"


def _stack_rows(trajectories) -> np.ndarray:
    if isinstance(trajectories, np.ndarray):
        arr = np.asarray(trajectories, dtype=np.float64)
        flat = arr.reshape(-1, arr.shape[-1]) if arr.ndim >= 2 else arr
    else:
        parts = [np.asarray(t, dtype=np.float64).reshape(-1, 6) for t in trajectories]
        if not parts:
            raise ValueError("fit needs at least one trajectory")
        flat = np.concatenate(parts)
    if flat.ndim != 2 or flat.shape[1] != 6:
        raise ValueError(f"trajectories must be (N, T, 6), (T, 6) or a list of (T, 6); got rows of {flat.shape}")
    if len(flat) == 0 or not np.all(np.isfinite(flat)):
        raise ValueError("trajectories must be non-empty and finite")
    return flat
