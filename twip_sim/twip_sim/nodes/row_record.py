"""A per-sample record of float64 rows in a bounded ring, streamed to a file in blocks.

Why: plant_sim records every sample of a run (the offline simulator's RECORD keys), and an
interactive run is open-ended; keeping the run in Python lists and dicts grew the process by
~90 MB/h. Here the memory is one fixed ring of ``ring`` rows; rows older than ``lag`` samples
are appended to ``path`` as raw float64 (no file: they are dropped), and ``finish()`` returns the
whole run as a read-only memmap of that file. Late values (a cascade state that arrives after
sample k) are accepted while their row is still in the ring.

No rclpy import: a plain core with explicit state.
"""
from __future__ import annotations

import os
import pathlib
from typing import Optional, Sequence

import numpy as np


class RowRecord:
    """Rows 0, 1, 2, ... begun in order; columns by key; NaN where nothing was set."""

    def __init__(self, keys: Sequence[str], path: Optional[os.PathLike] = None,
                 ring: int = 1024, lag: int = 512):
        if not 0 < lag < ring:
            raise ValueError(f"RowRecord: need 0 < lag < ring, got lag={lag!r} ring={ring!r}")
        self.keys = tuple(keys)
        self.col = {k: i for i, k in enumerate(self.keys)}
        if len(self.col) != len(self.keys):
            raise ValueError(f"RowRecord: duplicate keys in {self.keys}")
        self.ring, self.lag = int(ring), int(lag)
        self._buf = np.full((self.ring, len(self.keys)), np.nan)
        self.begun = 0  # rows [0, begun) exist
        self.written = 0  # rows [0, written) left the ring (to the file, or dropped)
        self.path = pathlib.Path(path) if path else None
        self._f = None
        self._closed = False
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")

    def begin(self, i: int) -> None:
        """Start row ``i`` (must be the next one); older rows may leave the ring."""
        if self._closed:
            raise ValueError("RowRecord: finished, no more rows")
        if i != self.begun:
            raise ValueError(f"RowRecord: row {i} begun out of order (next is {self.begun})")
        if self.begun - self.written >= self.ring:
            self._flush(self.begun - self.lag)
        self._buf[i % self.ring] = np.nan
        self.begun += 1

    def set(self, i: int, key: str, value: float) -> bool:
        """Set one value of row ``i``; False if that row is not (or no longer) in the ring."""
        if not self.written <= i < self.begun:
            return False
        self._buf[i % self.ring, self.col[key]] = value
        return True

    def get(self, i: int, key: str) -> Optional[float]:
        """Row ``i``'s value of ``key`` (NaN: not set yet); None if the row is not in the ring."""
        if not self.written <= i < self.begun:
            return None
        return float(self._buf[i % self.ring, self.col[key]])

    def set_many(self, i: int, values: dict) -> bool:
        if not self.written <= i < self.begun:
            return False
        row = self._buf[i % self.ring]
        for k, v in values.items():
            row[self.col[k]] = v
        return True

    def _flush(self, upto: int) -> None:
        upto = min(upto, self.begun)
        if upto <= self.written:
            return
        if self._f is not None:
            a, b = self.written % self.ring, upto % self.ring
            if a < b:
                self._f.write(self._buf[a:b].tobytes())
            else:  # wraps (or exactly one full ring)
                self._f.write(self._buf[a:].tobytes())
                self._f.write(self._buf[:b].tobytes())
        self.written = upto

    def finish(self) -> Optional[np.ndarray]:
        """Write every row out and return the run as an (rows, keys) read-only array (a
        memmap of the file; None without a file). Further rows cannot be added."""
        self._flush(self.begun)
        self._closed = True
        if self._f is None:
            return None
        self._f.close()
        self._f = None
        n = self.written
        if n == 0:
            return np.zeros((0, len(self.keys)))
        return np.memmap(self.path, dtype=np.float64, mode="r", shape=(n, len(self.keys)))

    def discard(self) -> None:
        """Remove the backing file (after the record has been saved elsewhere)."""
        if self._f is not None:
            self._f.close()
            self._f = None
        if self.path is not None:
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
