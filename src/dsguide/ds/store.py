"""A learned model as a file: the exact training set and parameters, no code (``.npz``, no pickle).

A study must name and keep the model its trials ran with: the browser app freezes the model when
a study starts (``study/model.npz``), every trial log names its :func:`model_digest`, and a server
restarted on the study's folder loads the frozen model instead of whatever it learned since.

What is stored is what :class:`~dsguide.ds.ModulatedDS` computes from: the base linear DS (its
attractor, gain matrix and speed cap), the GP's hyperparameters, inputs and targets, and the
modulation's clamps. Loading refits the GP on those arrays (one Cholesky factorisation), so the
loaded model predicts what the saved one did to rounding (tested to 1e-12). A file is read with
``allow_pickle=False``: it cannot run code, whoever wrote it.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..gp import GaussianProcess
from ..io import atomic_write_bytes
from .linear import LinearDS
from .modulated import ModulatedDS

__all__ = ["FORMAT", "ModelFileError", "load_model", "model_arrays", "model_digest", "save_model"]

FORMAT = "dsguide-model-1"
"""The ``format`` entry of a model file."""
_SCALARS = ("r_goal", "max_speed", "speed_scale_min", "speed_scale_max", "weight_cut", "weight_ramp", "min_speed")


class ModelFileError(UserError):
    """A model file that is not one, or is damaged; the message names the file and the entry."""


def model_arrays(model: ModulatedDS) -> dict[str, np.ndarray]:
    """Everything that defines ``model``, as named arrays (what :func:`save_model` writes)."""
    base = model.base
    if not isinstance(base, LinearDS):
        raise TypeError(f"a model file stores a ModulatedDS over a LinearDS; this base is {type(base).__name__}")
    gp = model.gp
    out = {
        "format": np.array(FORMAT),
        "angle_encoding": np.array(model.angle_encoding),
        "attractor": np.asarray(model.attractor, dtype=float),
        "base_gain": np.asarray(base.A, dtype=float),
        "base_max_speed": np.array(base.max_speed, dtype=float),
        "gp_params": np.array([gp.sf, gp.l, gp.sn2], dtype=float),
        "X": np.asarray(gp.X if gp.n_points else np.zeros((0, model.dim)), dtype=float),
        "Y": np.asarray(gp.Y if gp.n_points else np.zeros((0, 1)), dtype=float),
    }
    out.update({k: np.array(getattr(model, k), dtype=float) for k in _SCALARS})
    return out


def model_digest(model: ModulatedDS) -> str:
    """A short fingerprint of the model (SHA-256 of its arrays, 16 hex digits): the same model, the same digest."""
    h = hashlib.sha256()
    for key, value in sorted(model_arrays(model).items()):
        h.update(key.encode())
        h.update(np.ascontiguousarray(value).tobytes() if value.dtype.kind == "f" else str(value).encode())
    return h.hexdigest()[:16]


def save_model(path, model: ModulatedDS) -> Path:
    """Write ``model`` to ``path`` (``.npz``) atomically: a kill mid-write leaves the old file or none."""
    buf = io.BytesIO()
    np.savez(buf, **model_arrays(model))
    return atomic_write_bytes(path, buf.getvalue())


def load_model(path) -> ModulatedDS:
    """The model :func:`save_model` wrote (raises :class:`ModelFileError` naming what is wrong)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise ModelFileError(f"{path}: not a readable model file ({exc})") from None
    if str(data.get("format", "")) != FORMAT:
        raise ModelFileError(f"{path}: not a dsguide model file (format {str(data.get('format'))!r}, expected {FORMAT!r})")
    missing = sorted({"attractor", "base_gain", "base_max_speed", "gp_params", "X", "Y", "angle_encoding", *_SCALARS} - set(data))
    if missing:
        raise ModelFileError(f"{path}: missing entries {missing}")
    X, Y = data["X"], data["Y"]
    dim = data["attractor"].size
    if (
        X.ndim != 2
        or X.shape[1] != dim
        or Y.ndim != 2
        or Y.shape[0] != X.shape[0]
        or not (np.isfinite(X).all() and np.isfinite(Y).all())
    ):
        raise ModelFileError(f"{path}: training set of shapes {X.shape} and {Y.shape} does not fit a {dim}-D model")
    try:
        base = LinearDS(data["attractor"], gain=data["base_gain"], max_speed=float(data["base_max_speed"]))
        sf, l, sn2 = (float(v) for v in data["gp_params"])
        gp = GaussianProcess(sf=sf, l=l, sn2=sn2)
        if X.shape[0]:
            gp.fit(X, Y)
        scalars = {k: float(data[k]) for k in _SCALARS}
        return ModulatedDS(base, gp, angle_encoding=str(data["angle_encoding"]), **scalars)
    except ValueError as exc:
        raise ModelFileError(f"{path}: {exc}") from None
