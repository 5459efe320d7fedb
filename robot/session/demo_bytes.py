"""A demonstration's numbers as file bytes (NPZ, CSV) and their hash."""

from __future__ import annotations

import io

import numpy as np

from robot.session.atomic import sha256_bytes

__all__ = ["csv_bytes", "demonstration_hash", "npz_bytes"]


def demonstration_hash(states: np.ndarray, actions: np.ndarray) -> str:
    """SHA-256 of a demonstration's numbers (float64, C order; shapes included): equal data, equal hash."""
    s = np.ascontiguousarray(states, dtype=np.float64)
    a = np.ascontiguousarray(actions, dtype=np.float64)
    return sha256_bytes(repr((s.shape, a.shape)).encode() + s.tobytes() + a.tobytes())


def npz_bytes(states: np.ndarray, actions: np.ndarray) -> bytes:
    """The NPZ file (``states``, ``actions``) of a demonstration, as bytes."""
    buf = io.BytesIO()
    np.savez(buf, states=np.asarray(states, dtype=float), actions=np.asarray(actions, dtype=float))
    return buf.getvalue()


def csv_bytes(states: np.ndarray, actions: np.ndarray) -> bytes:
    """The CSV file (header ``x0.., u0..``) of a demonstration; ``repr`` floats, so reading it back is exact."""
    states, actions = np.asarray(states, dtype=float), np.asarray(actions, dtype=float)
    header = [f"x{i}" for i in range(states.shape[1])] + [f"u{i}" for i in range(actions.shape[1])]
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in np.hstack([states, actions])]
    return ("\n".join(lines) + "\n").encode("utf-8")
