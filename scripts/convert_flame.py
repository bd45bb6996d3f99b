#!/usr/bin/env python3
"""Convert a FLAME model pickle into the safetensors file that avatarback reads.

Usage:
    python3 scripts/convert_flame.py generic_model.pkl flame.safetensors [--lip-rings rings.json] [--n-shape 300]
    avatarback fit --flame flame.safetensors ...

Input: the FLAME 2020 ``generic_model.pkl`` or FLAME 2023 ``flame2023.pkl`` that you downloaded yourself from
https://flame.is.tue.mpg.de (MPI non-commercial licence: the model is never shipped with avatarback; do not commit
or redistribute the converted file either).

Requirements: Python 3.8+ and NumPy. Nothing else: chumpy and scipy are NOT needed. The pickle refers to
``chumpy.ch.Ch`` arrays and a ``scipy.sparse`` matrix; this script unpickles them into small stand-in classes and
reads their stored state (chumpy's ``x`` array; the CSC/CSR ``data``/``indices``/``indptr``/``_shape``), so the
conversion works in a clean environment. FLAME 2020 pickles were written by Python 2; they are read with
``encoding='latin1'``.

Output tensors (little-endian, float32 unless noted), in FLAME's own layout:
    v_template   [V, 3]
    f            [F, 3]   int32
    shapedirs    [V, 3, K]  (K = 400 for FLAME: 300 identity + 100 expression)
    posedirs     [V, 3, 36]
    J_regressor  [5, V]   dense
    weights      [V, 5]
    kintree_table [2, 5]  int32, root parent stored as -1
    lip_ring_upper, lip_ring_lower [15] int32  (only with --lip-rings)
Metadata: format = avatarback-flame-v1, source = the input file name, n_shape.

Teeth: avatarback adds the GaussianAvatars teeth (5023 -> 5143 vertices, 9976 -> 10144 faces) when the file
carries the two ordered 15-vertex lip rings. GaussianAvatars hard-codes these index lists; supply them yourself as
JSON ``{"upper": [15 ints], "lower": [15 ints]}`` with --lip-rings. Alternatively export GaussianAvatars' own
teeth-augmented model (v_template, f, shapedirs, posedirs, J_regressor, weights for 5143 vertices) with the same
keys; a 5143-vertex file is used as it is.
"""

import argparse
import json
import os
import pickle
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))  # checkpoint_io sits next to this script
from checkpoint_io import array_entry, write_safetensors  # noqa: E402


class _Stub:
    """Stand-in for any chumpy / scipy class found in the pickle: keeps the pickled state."""

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        if isinstance(state, dict):
            self.__dict__.update(state)
        elif isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):
            self.__dict__.update(state[1])
        else:
            self.__dict__["_state"] = state

    def __call__(self, *args, **kwargs):  # some reducers call the class object
        return _Stub(*args)


def _stub_factory(module, name):
    cls = type(name, (_Stub,), {"_module": module})
    return cls


# What a FLAME pickle may reference besides chumpy/scipy classes (stubbed): numpy's array reconstruction and a few
# builtins. Anything else (os.system, numpy.load, ...) is refused, so a crafted file cannot run code.
_ALLOWED_NUMPY = {"_reconstruct", "ndarray", "dtype", "scalar", "_frombuffer"}
_ALLOWED_BUILTINS = {"object", "set", "frozenset", "dict", "list", "tuple", "int", "float", "complex", "bool", "str",
                     "bytes", "bytearray", "slice", "range"}


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy") or module.startswith("scipy"):
            return _stub_factory(module, name)
        root = module.split(".")[0]
        allowed = (root == "numpy" and name in _ALLOWED_NUMPY) or (
            root in ("builtins", "__builtin__", "copyreg", "copy_reg", "_codecs")
            and (name in _ALLOWED_BUILTINS or name in ("_reconstructor", "encode")))
        if not allowed:
            raise pickle.UnpicklingError(f"refusing {module}.{name}: a FLAME pickle holds numpy arrays only")
        return super().find_class(module, name)


def _to_dense(obj, key):
    """A numpy array from a numpy array, a chumpy stand-in or a scipy.sparse stand-in."""
    if isinstance(obj, np.ndarray):
        return obj
    if isinstance(obj, _Stub):
        d = obj.__dict__
        if "x" in d:  # chumpy.Ch
            return np.asarray(d["x"])
        if "a" in d and isinstance(d["a"], np.ndarray):
            return d["a"]
        if {"data", "indices", "indptr"} <= set(d):  # scipy.sparse csc/csr
            shape = tuple(d.get("_shape") or d.get("shape"))
            data, indices, indptr = np.asarray(d["data"]), np.asarray(d["indices"]), np.asarray(d["indptr"])
            out = np.zeros(shape, dtype=np.float64)
            csc = "csc" in type(obj).__name__.lower() or "csc" in getattr(type(obj), "_module", "")
            if csc:
                for col in range(shape[1]):
                    for k in range(indptr[col], indptr[col + 1]):
                        out[indices[k], col] += data[k]
            else:
                for row in range(shape[0]):
                    for k in range(indptr[row], indptr[row + 1]):
                        out[row, indices[k]] += data[k]
            return out
    try:
        return np.asarray(obj)
    except Exception as exc:  # pragma: no cover - reported to the user
        raise SystemExit(f"error: cannot read `{key}` from the pickle ({type(obj).__name__}): {exc}")


def convert(src, dst, lip_rings=None, n_shape=300):
    try:
        with open(src, "rb") as f:
            model = _Unpickler(f, encoding="latin1").load()
    except OSError as e:
        raise SystemExit(f"error: {src}: cannot read: {e.strerror}")
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as e:
        raise SystemExit(f"error: {src}: not a FLAME pickle: {e}")
    if not isinstance(model, dict):
        raise SystemExit(f"error: {src}: expected a dict of FLAME arrays, got {type(model).__name__}")
    missing = [k for k in ("v_template", "f", "shapedirs", "posedirs", "J_regressor", "weights") if k not in model]
    if missing:
        raise SystemExit(f"error: {src}: missing keys {missing}")
    v_template = _to_dense(model["v_template"], "v_template").astype(np.float32)
    V = v_template.shape[0]
    faces = _to_dense(model["f"], "f").astype(np.int64)
    shapedirs = _to_dense(model["shapedirs"], "shapedirs").astype(np.float32)
    posedirs = _to_dense(model["posedirs"], "posedirs").astype(np.float32)
    j_regressor = _to_dense(model["J_regressor"], "J_regressor").astype(np.float32)
    weights = _to_dense(model["weights"], "weights").astype(np.float32)
    checks = [
        ("v_template", v_template.shape, (V, 3)),
        ("f", faces.shape[1:], (3,)),
        ("shapedirs", shapedirs.shape[:2], (V, 3)),
        ("posedirs", posedirs.shape, (V, 3, 36)),
        ("J_regressor", j_regressor.shape, (5, V)),
        ("weights", weights.shape, (V, 5)),
    ]
    for name, got, want in checks:
        if tuple(got) != tuple(want):
            raise SystemExit(f"error: {src}: `{name}` has shape {tuple(got)}, expected {want}")
    tensors = {
        "v_template": v_template,
        "f": faces.astype(np.int32),
        "shapedirs": shapedirs,
        "posedirs": posedirs,
        "J_regressor": j_regressor,
        "weights": weights,
    }
    if "kintree_table" in model:
        kt = _to_dense(model["kintree_table"], "kintree_table").astype(np.int64)
        kt[kt >= 2**31] = -1
        tensors["kintree_table"] = kt.astype(np.int32)
    if lip_rings:
        with open(lip_rings) as f:
            rings = json.load(f)
        for key in ("upper", "lower"):
            ring = np.asarray(rings[key], dtype=np.int32)
            if ring.shape != (15,) or ring.min() < 0 or ring.max() >= V:
                raise SystemExit(f"error: {lip_rings}: `{key}` must list 15 vertex indices below {V}")
            tensors[f"lip_ring_{key}"] = ring
    meta = {
        "format": "avatarback-flame-v1",
        "source": os.path.basename(src),
        "n_shape": str(min(n_shape, shapedirs.shape[2])),
    }
    write_safetensors(dst, [array_entry(name, np.ascontiguousarray(a)) for name, a in tensors.items()], meta)
    return tensors


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("pickle", help="generic_model.pkl or flame2023.pkl")
    p.add_argument("output", help="output .safetensors")
    p.add_argument("--lip-rings", help='JSON {"upper": [15], "lower": [15]} lip-ring vertex indices (adds teeth)')
    p.add_argument("--n-shape", type=int, default=300, help="identity components (the rest are expressions)")
    args = p.parse_args(argv)
    try:
        t = convert(args.pickle, args.output, args.lip_rings, args.n_shape)
    except SystemExit as e:  # bad input: one line naming the file, exit code 2 like the other converters
        print(e, file=sys.stderr)
        return 2
    v, f, k = t["v_template"].shape[0], t["f"].shape[0], t["shapedirs"].shape[2]
    print(f"wrote {args.output}: {v} vertices, {f} faces, {k} blendshapes")


if __name__ == "__main__":
    sys.exit(main())
