# checkpoint_io: the file handling the weight converters in scripts/ share (imported, not run).
#
# Reading PyTorch checkpoints without torch. A .pth file is a pickle, and unpickling an untrusted pickle can run any
# code, so the converters never use torch.load: RestrictedUnpickler resolves only the globals a plain state_dict
# needs (collections.OrderedDict, torch._utils._rebuild_tensor_v2 / _rebuild_tensor / _rebuild_parameter, and the
# torch.*Storage dtype markers a converter accepts) and refuses anything else, such as os.system. Tensors come back
# as Tensor stand-ins (a strided view of a storage's raw bytes). Both file formats are read: the zip format
# (torch >= 1.6: `<name>/data.pkl` plus one raw file per storage) and the legacy pre-1.6 format (a sequence of
# pickles followed by the raw storages).
#
# Writing safetensors: an 8-byte little-endian header length, the JSON header (metadata first, padded with spaces to
# a multiple of 8 bytes), then the tensors' little-endian bytes, written to a temporary name and renamed, so a failed
# conversion leaves nothing behind.
#
# Standard library only: the torch-free converters must run with a bare Python 3.8+. array_entry takes numpy arrays
# but does not import numpy itself.

import collections
import hashlib
import io
import json
import os
import pickle
import struct
import zipfile

# torch storage class name -> (safetensors dtype, bytes per element, struct code for unpacking or byte swapping)
STORAGE_TYPES = {
    "FloatStorage": ("F32", 4, "f"),
    "DoubleStorage": ("F64", 8, "d"),
    "HalfStorage": ("F16", 2, "e"),
    "BFloat16Storage": ("BF16", 2, "H"),
    "LongStorage": ("I64", 8, "q"),
}

# The first pickle of a legacy (pre-1.6) checkpoint.
LEGACY_MAGIC = 0x1950A86A20F9469CFC6C

# numpy dtype (little-endian form) -> safetensors dtype, for array_entry.
NUMPY_DTYPES = {"<f4": "F32", "<i4": "I32"}


class ConversionError(Exception):
    """A problem with an input file, reported as one line."""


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
        """The elements in row-major order, as bytes of the storage's dtype and byte order."""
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

    def little_endian_bytes(self, byteorder):
        """contiguous_bytes() in little-endian order, given the byte order the checkpoint was written in."""
        raw, stype = self.contiguous_bytes(), self.storage.stype
        if byteorder == "little" or stype.itemsize == 1:
            return raw
        n = len(raw) // stype.itemsize
        return struct.pack(f"<{n}{stype.code}", *struct.unpack(f">{n}{stype.code}", raw))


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
    """Resolves only the globals of a plain state_dict and the storage classes named in `storage_types`; storages
    are looked up by key through `fetch(key, stype)`."""

    def __init__(self, file, fetch, storage_types):
        super().__init__(file)
        self.fetch, self.storage_types = fetch, storage_types

    def find_class(self, module, name):
        if module == "torch" and name in self.storage_types:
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


def unpickle(unpickler, what=None):
    """unpickler.load(), with any failure but a ConversionError reported as one that names `what`."""
    try:
        return unpickler.load()
    except ConversionError:
        raise
    except Exception as exc:
        raise ConversionError(f"cannot unpickle {what}: {exc}" if what else f"cannot unpickle: {exc}") from None


def read_zip_checkpoint(path, storage_types, little_endian_only=True):
    """(top-level object, byte order) of a zip-format .pth file; other byte orders than 'little' are refused unless
    `little_endian_only` is false."""
    with zipfile.ZipFile(path) as archive:
        pkls = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pkls) != 1:
            raise ConversionError("the archive does not hold exactly one <name>/data.pkl")
        prefix = pkls[0][: -len("/data.pkl")]
        byteorder = "little"
        if f"{prefix}/byteorder" in archive.namelist():
            byteorder = archive.read(f"{prefix}/byteorder").decode().strip()
            if little_endian_only and byteorder != "little":
                raise ConversionError(f"byte order '{byteorder}' is not supported")
        storages = {}

        def fetch(key, stype):
            if key not in storages:
                try:
                    storages[key] = Storage(stype, archive.read(f"{prefix}/data/{key}"))
                except KeyError:
                    raise ConversionError(f"storage {key} is missing from the archive") from None
            return storages[key]

        with archive.open(pkls[0]) as f:
            obj = unpickle(RestrictedUnpickler(f, fetch, storage_types), pkls[0])
    return obj, byteorder


def read_legacy_checkpoint(raw, storage_types):
    """The top-level object of a legacy (pre-1.6) .pth file: magic, protocol and system-info pickles, the object
    pickle, the list of storage keys, then each storage as an int64 element count and its raw bytes."""
    f = io.BytesIO(raw)
    header = [unpickle(RestrictedUnpickler(f, None, storage_types), "the file header") for _ in range(3)]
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

    obj = unpickle(RestrictedUnpickler(f, fetch, storage_types), "the state_dict pickle")
    keys = unpickle(RestrictedUnpickler(f, None, storage_types), "the storage key list")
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


def array_entry(name, array):
    """A write_safetensors entry for a numpy array (float32 or int32, any byte order)."""
    little = array.dtype.newbyteorder("<")
    if little.str not in NUMPY_DTYPES:
        raise ValueError(f"'{name}': no safetensors dtype for numpy {array.dtype}")
    return name, NUMPY_DTYPES[little.str], list(array.shape), array.astype(little, copy=False).tobytes()


def write_safetensors(path, entries, metadata):
    """Writes (name, safetensors dtype, shape, little-endian bytes) entries, in their order, and the metadata."""
    header = {"__metadata__": metadata}
    blobs, offset = [], 0
    for name, dtype, shape, raw in entries:
        header[name] = {"dtype": dtype, "shape": list(shape), "data_offsets": [offset, offset + len(raw)]}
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
