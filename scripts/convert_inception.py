#!/usr/bin/env python3
"""Convert pytorch-fid's FID Inception weights (.pth) into the safetensors file avatarback reads.

Usage:
    python3 scripts/convert_inception.py pt_inception-2015-12-05-6726825d.pth fid_inception.safetensors
    python3 scripts/convert_inception.py --no-verify other_name.pth fid_inception.safetensors

Input: pytorch-fid's `pt_inception-2015-12-05-6726825d.pth`, which you download yourself from the GitHub release
of mseitzer/pytorch-fid (`FID_WEIGHTS_URL` in `pytorch_fid/inception.py`); the weights are the TF Inception-v3
graph of 2015-12-05 (Apache-2.0) converted by pytorch-fid. It is the state_dict of torchvision's `Inception3` with
1008 classes and no auxiliary head: the same names avatarback uses.

Checks: by the torch.hub naming convention, `6726825d` in the file name is the start of the file's SHA-256. This is
not confirmed by pytorch-fid's documentation, so a different hash only prints a warning (and is recorded in the
output's metadata); --no-verify skips the comparison. A classifier of the wrong size (`fc.weight` not [1008, 2048],
e.g. torchvision's ImageNet Inception with 1000 classes, which gives different features) is refused.

Requirements: Python 3.8+ and nothing else; PyTorch is NOT needed and NOT imported. Both PyTorch file formats are
read: the zip format (torch >= 1.6: `<name>/data.pkl` plus one raw file per storage) and the legacy format (a
sequence of pickles followed by the raw storages). The pickle is read with a restricted unpickler that resolves only
the names a state_dict needs (collections.OrderedDict, torch._utils._rebuild_tensor_v2 / _rebuild_tensor /
_rebuild_parameter, the torch.*Storage dtype markers); anything else, such as a reference to os.system, stops the
conversion, so no code from the file is ever run.

Output: every tensor on the pool3 path as little-endian float32 under its torchvision name (float64 and float16
storages are converted); `fc.*` and the `*.num_batches_tracked` counters are left out. Metadata: format, source (file
name), source_sha256, sha256_prefix_check, bn_eps. The file is written to a temporary name and renamed, so a failed
conversion leaves nothing behind.
"""

import argparse
import array
import collections
import hashlib
import io
import json
import os
import pickle
import struct
import sys
import zipfile

FORMAT = "avatarback-fid-inception-v1"
EXPECTED_SHA256_PREFIX = "6726825d"
LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
FC_SHAPE = (1008, 2048)
CONV_LAYERS = 94

# torch storage class name -> (dtype name, bytes per element, struct code)
STORAGE_TYPES = {
    "FloatStorage": ("F32", 4, "f"),
    "DoubleStorage": ("F64", 8, "d"),
    "HalfStorage": ("F16", 2, "e"),
    "LongStorage": ("I64", 8, "q"),
}


class ConversionError(Exception):
    """A problem with the input file, reported as one line."""


class StorageType:
    """Stand-in for a torch.*Storage class: only its name (the dtype) matters."""

    def __init__(self, name):
        self.name = name
        self.dtype, self.itemsize, self.code = STORAGE_TYPES[name]


class Storage:
    """The raw bytes of one storage (filled in later for the legacy format)."""

    def __init__(self, stype, data=None):
        self.stype, self.data = stype, data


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
        """The elements in row-major order, as bytes of the storage's dtype (little-endian)."""
        es, n, data = self.storage.stype.itemsize, self.numel(), self.storage.data
        if data is None:
            raise ConversionError("a tensor refers to a storage that the file does not contain")
        expected, acc = [], 1
        for s in reversed(self.size):
            expected.insert(0, acc)
            acc *= s
        if n == 0:
            return b""
        if all(sz == 1 or st == ex for sz, st, ex in zip(self.size, self.stride, expected)):
            start = self.offset * es
            if self.offset < 0 or start + n * es > len(data):
                raise ConversionError("a tensor reaches past the end of its storage")
            return data[start : start + n * es]
        out = bytearray(n * es)
        for flat in range(n):
            rem, pos = flat, self.offset
            for sz, st in zip(reversed(self.size), reversed(self.stride)):
                pos += (rem % sz) * st
                rem //= sz
            if pos < 0 or (pos + 1) * es > len(data):
                raise ConversionError("a tensor reaches past the end of its storage")
            out[flat * es : (flat + 1) * es] = data[pos * es : (pos + 1) * es]
        return bytes(out)

    def float32_bytes(self):
        """The elements as little-endian float32 bytes."""
        raw, stype = self.contiguous_bytes(), self.storage.stype
        if stype.dtype == "F32":
            return raw
        if stype.dtype in ("F64", "F16"):
            values = struct.unpack(f"<{len(raw) // stype.itemsize}{stype.code}", raw)
            out = array.array("f", values)
            if sys.byteorder == "big":
                out.byteswap()
            return out.tobytes()
        raise ConversionError(f"a {stype.dtype} tensor cannot become float32 weights")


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
    """Resolves only the globals of a plain state_dict; storages are looked up by key through `fetch(key, stype)`."""

    def __init__(self, file, fetch):
        super().__init__(file)
        self.fetch = fetch

    def find_class(self, module, name):
        if module == "torch" and name in STORAGE_TYPES:
            return StorageType(name)
        if (module, name) in ALLOWED:
            return ALLOWED[(module, name)]
        raise ConversionError(f"refusing to load {module}.{name}: not part of a plain state_dict")

    def persistent_load(self, pid):
        if not (isinstance(pid, tuple) and len(pid) >= 3 and pid[0] == "storage"):
            raise ConversionError(f"unsupported persistent id {pid!r}")
        stype = pid[1]
        if not isinstance(stype, StorageType):
            raise ConversionError(f"unsupported storage type {stype!r}")
        if len(pid) >= 6 and pid[5] is not None:
            raise ConversionError("storage views (legacy view_metadata) are not supported")
        return self.fetch(str(pid[2]), stype)


def read_zip_checkpoint(path):
    """The top-level object of a zip-format .pth file."""
    with zipfile.ZipFile(path) as archive:
        pkls = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pkls) != 1:
            raise ConversionError("the archive does not hold exactly one <name>/data.pkl")
        prefix = pkls[0][: -len("/data.pkl")]
        if f"{prefix}/byteorder" in archive.namelist():
            order = archive.read(f"{prefix}/byteorder").decode().strip()
            if order != "little":
                raise ConversionError(f"byte order '{order}' is not supported")
        storages = {}

        def fetch(key, stype):
            if key not in storages:
                try:
                    storages[key] = Storage(stype, archive.read(f"{prefix}/data/{key}"))
                except KeyError:
                    raise ConversionError(f"storage {key} is missing from the archive") from None
            return storages[key]

        with archive.open(pkls[0]) as f:
            return unpickle(RestrictedUnpickler(f, fetch), pkls[0])


def read_legacy_checkpoint(raw):
    """The top-level object of a legacy (pre-1.6) .pth file: magic, protocol and system-info pickles, the object
    pickle, the list of storage keys, then each storage as an int64 element count and its raw bytes."""
    f = io.BytesIO(raw)
    header = [unpickle(RestrictedUnpickler(f, None), "the file header") for _ in range(3)]
    if header[0] != LEGACY_MAGIC:
        raise ConversionError("not a PyTorch checkpoint (neither a zip archive nor the legacy format)")
    if isinstance(header[2], dict) and not header[2].get("little_endian", True):
        raise ConversionError("big-endian legacy checkpoints are not supported")
    storages = {}

    def fetch(key, stype):
        if key not in storages:
            storages[key] = Storage(stype)
        elif storages[key].stype.name != stype.name:
            raise ConversionError(f"storage {key} is used with two dtypes")
        return storages[key]

    obj = unpickle(RestrictedUnpickler(f, fetch), "the state_dict pickle")
    keys = unpickle(RestrictedUnpickler(f, None), "the storage key list")
    if not isinstance(keys, list):
        raise ConversionError("the storage key list is not a list")
    for key in keys:
        key = str(key)
        if key not in storages:
            raise ConversionError(f"storage {key} is listed but never used")
        count = f.read(8)
        if len(count) != 8:
            raise ConversionError(f"the file ends before storage {key}")
        nbytes = struct.unpack("<q", count)[0] * storages[key].stype.itemsize
        data = f.read(nbytes)
        if nbytes < 0 or len(data) != nbytes:
            raise ConversionError(f"the file ends inside storage {key}")
        storages[key].data = data
    return obj


def unpickle(unpickler, what):
    try:
        return unpickler.load()
    except ConversionError:
        raise
    except Exception as exc:
        raise ConversionError(f"cannot unpickle {what}: {exc}") from None


def read_checkpoint(path):
    if zipfile.is_zipfile(path):
        return read_zip_checkpoint(path)
    with open(path, "rb") as f:
        return read_legacy_checkpoint(f.read())


def pool3_tensors(obj):
    """The state_dict's tensors on the pool3 path ('module.' prefixes stripped), after the structural checks."""
    if not isinstance(obj, dict):
        raise ConversionError(f"expected a state_dict at the top level, found {type(obj).__name__}")
    out = collections.OrderedDict()
    for name, value in obj.items():
        name = str(name)
        while name.startswith("module."):
            name = name[len("module.") :]
        if not isinstance(value, Tensor):
            raise ConversionError(f"entry '{name}' is a {type(value).__name__}, not a tensor")
        if name == "fc.weight" and value.size != FC_SHAPE:
            raise ConversionError(
                f"fc.weight has shape {list(value.size)}, not {list(FC_SHAPE)}: this is not the FID Inception "
                "(torchvision's ImageNet Inception-v3 has 1000 classes and gives different features)"
            )
        if name.startswith("fc.") or name.endswith(".num_batches_tracked"):
            continue
        if not (name.startswith("Conv2d_") or name.startswith("Mixed_")):
            raise ConversionError(f"unexpected tensor '{name}': not part of the FID Inception's pool3 path")
        if name in out:
            raise ConversionError(f"two tensors are named '{name}' once 'module.' is stripped")
        out[name] = value
    convs = sum(1 for n in out if n.endswith(".conv.weight"))
    if convs != CONV_LAYERS:
        raise ConversionError(f"{convs} convolution weights found; the FID Inception has {CONV_LAYERS}")
    return out


def write_safetensors(path, tensors, metadata):
    header = {"__metadata__": metadata}
    blobs, offset = [], 0
    for name in sorted(tensors):
        raw = tensors[name].float32_bytes()
        header[name] = {"dtype": "F32", "shape": list(tensors[name].size), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - len(text) % 8) % 8)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "wb") as f:
            f.write(struct.pack("<Q", len(text)))
            f.write(text)
            for raw in blobs:
                f.write(raw)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def convert(src, dst, verify=True, warn=None):
    """Converts `src` to `dst`; returns (tensor count, sha256, prefix check result)."""
    digest = sha256_of(src)
    if not verify:
        check = "skipped"
    elif digest.startswith(EXPECTED_SHA256_PREFIX):
        check = "match"
    else:
        check = "mismatch"
        if warn:
            warn(
                f"warning: {src}: SHA-256 {digest[:16]}… does not start with {EXPECTED_SHA256_PREFIX} (the torch.hub "
                "prefix of pytorch-fid's file; unconfirmed); converting anyway, pass --no-verify to skip this check"
            )
    tensors = pool3_tensors(read_checkpoint(src))
    metadata = {
        "format": FORMAT,
        "source": os.path.basename(src),
        "source_sha256": digest,
        "sha256_prefix_check": f"{check} ({EXPECTED_SHA256_PREFIX})",
        "bn_eps": "0.001",
    }
    write_safetensors(dst, tensors, metadata)
    return len(tensors), digest, check


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="pytorch-fid's pt_inception-2015-12-05-6726825d.pth")
    p.add_argument("output", help="output .safetensors")
    p.add_argument("--no-verify", action="store_true", help="skip the SHA-256 prefix comparison")
    args = p.parse_args(argv)
    try:
        n, digest, check = convert(args.checkpoint, args.output, not args.no_verify, lambda m: print(m, file=sys.stderr))
    except (ConversionError, OSError) as exc:
        print(f"error: {args.checkpoint}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}: {n} tensors, source sha256 {digest} (prefix check: {check})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
