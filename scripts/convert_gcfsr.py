#!/usr/bin/env python3
"""Convert a released GCFSR checkpoint (.pth) into the safetensors file that avatarback reads.

Usage:
    python3 scripts/convert_gcfsr.py --kind controllable gcfsr_1024.pth gcfsr_1024.safetensors
    python3 scripts/convert_gcfsr.py --kind blind gcfsr_blind_512.pth gcfsr_blind_512.safetensors

Input: a checkpoint you downloaded yourself from GCFSR's model zoo (hejingwenhejingwen/GCFSR). No licence is stated
for the released weights, and they were trained on FFHQ (CC BY-NC-SA 4.0): do not commit or redistribute the
converted file.
  * GCFSR(1024), "gcfsr-1024": a BasicSR training checkpoint {'params': ..., 'params_ema': ...}; the EMA weights
    ('params_ema') are the ones GCFSR's inference loads and the ones converted (override with --key).
  * GCFSR_blind(512), "gcfsr_blind_512.pth": a plain state_dict at the top level.
The kind cannot be told from the tensors (both networks have the same names), so --kind is required.

Requirements: Python 3.8+ and nothing else. PyTorch is NOT needed and NOT imported. The checkpoint is PyTorch's zip
format (torch >= 1.6): `<name>/data.pkl` plus one raw file per storage. The pickle is read with a restricted
unpickler that resolves only the names a state_dict needs (collections.OrderedDict, torch._utils._rebuild_tensor_v2
and _rebuild_parameter, and the torch.*Storage dtype markers); anything else, such as a reference to os.system,
stops the conversion, so no code from the file is ever run. The pre-1.6 legacy format is not supported: re-save such
a file with torch.save(torch.load(path), path) in a trusted environment first.

Output: every tensor under its GCFSR state_dict name ('module.' prefixes stripped), in its stored dtype (float32,
float16, bfloat16 or float64), little-endian. Metadata: format, kind, out_size, num_style_feat, source (file name),
source_sha256, source_key (the checkpoint entry converted).
"""

import argparse
import collections
import hashlib
import json
import os
import pickle
import struct
import sys
import zipfile

FORMAT = "avatarback-gcfsr-v1"

# torch storage class name -> (safetensors dtype, bytes per element, struct code for byte swapping)
STORAGE_TYPES = {
    "FloatStorage": ("F32", 4, "f"),
    "HalfStorage": ("F16", 2, "e"),
    "BFloat16Storage": ("BF16", 2, "H"),
    "DoubleStorage": ("F64", 8, "d"),
}


class ConversionError(Exception):
    """A problem with the input file, reported as one line."""


class StorageType:
    """Stand-in for a torch.*Storage class: only its name (the dtype) matters."""

    def __init__(self, name):
        self.name = name
        self.dtype, self.itemsize, self.code = STORAGE_TYPES[name]


class Storage:
    """The raw bytes of one storage, read from the archive."""

    def __init__(self, stype, data):
        self.stype = stype
        self.data = data


class Tensor:
    """A strided view of a storage, as torch._utils._rebuild_tensor_v2 describes it."""

    def __init__(self, storage, offset, size, stride):
        self.storage, self.offset, self.size, self.stride = storage, int(offset), tuple(size), tuple(stride)

    def numel(self):
        n = 1
        for s in self.size:
            n *= s
        return n

    def contiguous_bytes(self):
        """The elements in row-major order as bytes of the storage's dtype and byte order."""
        es = self.storage.stype.itemsize
        n = self.numel()
        expected = []
        acc = 1
        for s in reversed(self.size):
            expected.insert(0, acc)
            acc *= s
        data = self.storage.data
        if n == 0:
            return b""
        if all(sz == 1 or st == ex for sz, st, ex in zip(self.size, self.stride, expected)):
            start = self.offset * es
            if start + n * es > len(data):
                raise ConversionError("a tensor reaches past the end of its storage")
            return data[start : start + n * es]
        out = bytearray(n * es)
        for flat in range(n):
            rem, pos = flat, self.offset
            for sz, st in zip(reversed(self.size), reversed(self.stride)):
                pos += (rem % sz) * st
                rem //= sz
            if (pos + 1) * es > len(data) or pos < 0:
                raise ConversionError("a tensor reaches past the end of its storage")
            out[flat * es : (flat + 1) * es] = data[pos * es : (pos + 1) * es]
        return bytes(out)


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False, backward_hooks=None, metadata=None):
    if not isinstance(storage, Storage):
        raise ConversionError("_rebuild_tensor_v2 without a storage")
    return Tensor(storage, storage_offset, size, stride)


def _rebuild_tensor(storage, storage_offset, size, stride):
    return _rebuild_tensor_v2(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None):
    return data


ALLOWED = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch._utils", "_rebuild_tensor"): _rebuild_tensor,
    ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
}


class RestrictedUnpickler(pickle.Unpickler):
    """Resolves only the globals of a plain state_dict; storages come from the archive."""

    def __init__(self, file, archive, prefix):
        super().__init__(file)
        self.archive, self.prefix = archive, prefix
        self.storages = {}

    def find_class(self, module, name):
        if module == "torch" and name in STORAGE_TYPES:
            return StorageType(name)
        if (module, name) in ALLOWED:
            return ALLOWED[(module, name)]
        raise ConversionError(f"refusing to load {module}.{name}: not part of a plain state_dict")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) >= 3 and pid[0] == "storage"):
            raise ConversionError(f"unsupported persistent id {pid!r}")
        stype, key = pid[1], str(pid[2])
        if not isinstance(stype, StorageType):
            raise ConversionError(f"unsupported storage type {stype!r}")
        if key not in self.storages:
            try:
                data = self.archive.read(f"{self.prefix}/data/{key}")
            except KeyError:
                raise ConversionError(f"storage {key} is missing from the archive") from None
            self.storages[key] = Storage(stype, data)
        return self.storages[key]


def read_checkpoint(path):
    """The unpickled top-level object of a zip-format .pth file, and the archive's byte order."""
    if not zipfile.is_zipfile(path):
        raise ConversionError("not a zip-format PyTorch checkpoint (legacy pre-1.6 files are not supported)")
    with zipfile.ZipFile(path) as archive:
        pkls = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pkls) != 1:
            raise ConversionError("the archive does not hold exactly one <name>/data.pkl")
        prefix = pkls[0][: -len("/data.pkl")]
        byteorder = "little"
        if f"{prefix}/byteorder" in archive.namelist():
            byteorder = archive.read(f"{prefix}/byteorder").decode().strip()
        with archive.open(pkls[0]) as f:
            try:
                obj = RestrictedUnpickler(f, archive, prefix).load()
            except ConversionError:
                raise
            except Exception as exc:
                raise ConversionError(f"cannot unpickle {pkls[0]}: {exc}") from None
    return obj, byteorder


def select_state_dict(obj, key):
    """The state_dict to convert: obj[key] (None: obj itself), with 'module.' prefixes stripped."""
    if not isinstance(obj, dict):
        raise ConversionError(f"expected a dict at the top level, found {type(obj).__name__}")
    if key is not None:
        if key not in obj:
            raise ConversionError(f"no entry '{key}' at the top level (found {sorted(map(str, obj))})")
        obj = obj[key]
        if not isinstance(obj, dict):
            raise ConversionError(f"entry '{key}' is a {type(obj).__name__}, not a state_dict")
    out = collections.OrderedDict()
    for name, value in obj.items():
        if not isinstance(value, Tensor):
            hint = " (a training checkpoint? pass --key params_ema)" if isinstance(value, dict) else ""
            raise ConversionError(f"entry '{name}' is a {type(value).__name__}, not a tensor{hint}")
        name = str(name)
        while name.startswith("module."):
            name = name[len("module.") :]
        if name in out:
            raise ConversionError(f"two tensors are named '{name}' once 'module.' is stripped")
        out[name] = value
    return out


def architecture(tensors):
    """(out_size, num_style_feat) read off the shapes, as avatarback does."""
    downs = 0
    while f"conv_body_down.{downs}.1.weight" in tensors:
        downs += 1
    log_size = downs + 4
    if "final_linear.weight" not in tensors:
        raise ConversionError("no final_linear.weight: not a GCFSR state_dict")
    num_latent = 2 * log_size - 6
    rows = tensors["final_linear.weight"].size[0]
    if rows % num_latent:
        raise ConversionError(f"final_linear has {rows} outputs, not a multiple of {num_latent} style codes")
    return 2**log_size, rows // num_latent


def to_little_endian(raw, stype, byteorder):
    if byteorder == "little" or stype.itemsize == 1:
        return raw
    n = len(raw) // stype.itemsize
    return struct.pack(f"<{n}{stype.code}", *struct.unpack(f">{n}{stype.code}", raw))


def write_safetensors(path, tensors, byteorder, metadata):
    header = {"__metadata__": metadata}
    blobs, offset = [], 0
    for name, t in tensors.items():
        raw = to_little_endian(t.contiguous_bytes(), t.storage.stype, byteorder)
        header[name] = {"dtype": t.storage.stype.dtype, "shape": list(t.size), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for raw in blobs:
            f.write(raw)
    os.replace(tmp, path)


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def convert(src, dst, kind, key="auto"):
    if key == "auto":
        key = "params_ema" if kind == "controllable" else None
    elif key == "":
        key = None
    obj, byteorder = read_checkpoint(src)
    tensors = select_state_dict(obj, key)
    out_size, num_style_feat = architecture(tensors)
    metadata = {
        "format": FORMAT,
        "kind": kind,
        "out_size": str(out_size),
        "num_style_feat": str(num_style_feat),
        "source": os.path.basename(src),
        "source_sha256": sha256_of(src),
        "source_key": key or "",
    }
    write_safetensors(dst, tensors, byteorder, metadata)
    return len(tensors), out_size, num_style_feat


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="GCFSR .pth file")
    p.add_argument("output", help="output .safetensors")
    p.add_argument("--kind", required=True, choices=["controllable", "blind"], help="GCFSR (controllable) or GCFSR_blind")
    p.add_argument(
        "--key",
        default="auto",
        help="checkpoint entry holding the state_dict: 'auto' (params_ema for controllable, the top level for blind), "
        "a name such as params, or '' for the top level",
    )
    args = p.parse_args(argv)
    try:
        n, size, feat = convert(args.checkpoint, args.output, args.kind, args.key)
    except (ConversionError, OSError) as exc:
        print(f"error: {args.checkpoint}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}: {n} tensors, {args.kind} GCFSR, out_size {size}, num_style_feat {feat}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
