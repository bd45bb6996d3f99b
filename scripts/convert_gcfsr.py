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
import os
import sys
import zipfile

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))  # checkpoint_io sits next to this script
from checkpoint_io import ConversionError, Tensor, read_zip_checkpoint, sha256_of, write_safetensors  # noqa: E402

FORMAT = "avatarback-gcfsr-v1"

# The torch storage classes (dtypes) a GCFSR checkpoint may hold.
STORAGE_TYPES = ("FloatStorage", "HalfStorage", "BFloat16Storage", "DoubleStorage")


def read_checkpoint(path):
    """The unpickled top-level object of a zip-format .pth file, and the archive's byte order."""
    if not zipfile.is_zipfile(path):
        raise ConversionError("not a zip-format PyTorch checkpoint (legacy pre-1.6 files are not supported)")
    return read_zip_checkpoint(path, STORAGE_TYPES, little_endian_only=False)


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
    entries = [
        (name, t.storage.stype.dtype, t.size, t.little_endian_bytes(byteorder)) for name, t in tensors.items()
    ]
    write_safetensors(dst, entries, metadata)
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
