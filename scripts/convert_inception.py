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
import os
import struct
import sys
import zipfile

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))  # checkpoint_io sits next to this script
from checkpoint_io import (  # noqa: E402
    ConversionError,
    Tensor,
    read_legacy_checkpoint,
    read_zip_checkpoint,
    sha256_of,
    write_safetensors,
)

FORMAT = "avatarback-fid-inception-v1"
EXPECTED_SHA256_PREFIX = "6726825d"
FC_SHAPE = (1008, 2048)
CONV_LAYERS = 94

# The torch storage classes (dtypes) pytorch-fid's file may hold (int64: the BatchNorm counters, which are dropped).
STORAGE_TYPES = ("FloatStorage", "DoubleStorage", "HalfStorage", "LongStorage")


def read_checkpoint(path):
    """The top-level object of a little-endian .pth file in either format."""
    if zipfile.is_zipfile(path):
        return read_zip_checkpoint(path, STORAGE_TYPES)[0]
    with open(path, "rb") as f:
        return read_legacy_checkpoint(f.read(), STORAGE_TYPES)


def float32_bytes(tensor):
    """The elements as little-endian float32 bytes (both readers refuse big-endian files)."""
    raw, stype = tensor.contiguous_bytes(), tensor.storage.stype
    if stype.dtype == "F32":
        return raw
    if stype.dtype in ("F64", "F16"):
        values = struct.unpack(f"<{len(raw) // stype.itemsize}{stype.code}", raw)
        out = array.array("f", values)
        if sys.byteorder == "big":
            out.byteswap()
        return out.tobytes()
    raise ConversionError(f"a {stype.dtype} tensor cannot become float32 weights")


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
    entries = [(name, "F32", tensors[name].size, float32_bytes(tensors[name])) for name in sorted(tensors)]
    write_safetensors(dst, entries, metadata)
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
