"""Named layouts of flat vectors: states, inputs, parameters, outputs.

A Layout is an ordered list of blocks, each a list of scalar names. It turns a vector into named
parts and back, for NumPy arrays and CasADi expressions alike.
"""

from __future__ import annotations

import numpy as np


class Layout:
    def __init__(self, blocks: list[tuple[str, list[str]]]):
        self.blocks = [(b, list(names)) for b, names in blocks]
        self.names: list[str] = [n for _, names in self.blocks for n in names]
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"duplicate names in layout: {self.names}")
        self.size = len(self.names)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._slices = {}
        i = 0
        for b, names in self.blocks:
            self._slices[b] = slice(i, i + len(names))
            i += len(names)

    def __len__(self) -> int:
        return self.size

    def __repr__(self) -> str:
        return "Layout(" + ", ".join(f"{b}={names}" for b, names in self.blocks) + ")"

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no entry {name!r}; expected one of {self.names}") from None

    def slice(self, block: str) -> slice:
        try:
            return self._slices[block]
        except KeyError:
            raise KeyError(f"no block {block!r}; expected one of {list(self._slices)}") from None

    def indices(self, keys) -> list[int]:
        """Positions of names or whole blocks, in the order given: ["attitude", "vz"] ->
        the three attitude indices, then that of vz."""
        out: list[int] = []
        for k in [keys] if isinstance(keys, str) else keys:
            if k in self._slices:
                out += list(range(self._slices[k].start, self._slices[k].stop))
            else:
                out.append(self.index(k))
        return out

    def get(self, vec, key):
        """One entry (a name) or one block of a vector (NumPy or CasADi), or, with a list of
        names and blocks, those entries in that order. For a NumPy array of shape (..., size)
        the last axis is the one indexed, so trajectories (n, size) work too."""
        if isinstance(key, str) and key in self._slices:
            s = self._slices[key]
        elif isinstance(key, str):
            s = self.index(key)
        else:
            s = self.indices(key)
        if isinstance(vec, np.ndarray):
            return vec[..., s]
        if isinstance(s, list):
            return vec[s] if len(s) != 1 else vec[s[0]]
        return vec[s]

    def set(self, vec: np.ndarray, key, value) -> np.ndarray:
        """vec with one entry, block or list of them replaced (NumPy, in place; returned)."""
        if isinstance(key, str) and key in self._slices:
            vec[..., self._slices[key]] = value
        elif isinstance(key, str):
            vec[..., self.index(key)] = value
        else:
            vec[..., self.indices(key)] = value
        return vec

    def subset(self, blocks) -> Layout:
        """A Layout of some of the blocks, in this layout's order."""
        missing = [b for b in blocks if b not in self._slices]
        if missing:
            raise KeyError(f"no blocks {missing}; expected some of {list(self._slices)}")
        return Layout([(b, names) for b, names in self.blocks if b in blocks])

    def split(self, vec) -> dict:
        """Block name -> sub-vector (works on CasADi SX/MX/DM and NumPy)."""
        return {b: vec[s] for b, s in self._slices.items()}

    def to_dict(self, vec) -> dict[str, float]:
        v = np.asarray(vec, dtype=float).ravel()
        if v.size != self.size:
            raise ValueError(f"vector has {v.size} entries; expected {self.size} ({self.names})")
        return {n: float(v[i]) for i, n in enumerate(self.names)}

    def from_dict(self, values: dict[str, float], base=None) -> np.ndarray:
        """A vector from named values; missing names take `base` (default zero)."""
        v = np.zeros(self.size) if base is None else np.array(base, dtype=float).ravel().copy()
        for n, x in values.items():
            v[self.index(n)] = x
        return v

    def column(self, traj: np.ndarray, name: str) -> np.ndarray:
        """One named component of a trajectory stored as (n_steps, size) or (size, n_steps)."""
        a = np.asarray(traj)
        i = self.index(name)
        return a[:, i] if a.shape[-1] == self.size else a[i, :]
