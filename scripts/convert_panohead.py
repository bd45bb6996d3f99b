#!/usr/bin/env python3
"""Convert a PanoHead generator pickle (.pkl) into the safetensors file `avatarback generate --prior` reads.

PanoHead's pickles hold `torch.nn.Module` objects whose classes embed their own source code, executed when the pickle
is loaded, so they can only be opened by Python with the PanoHead repository (`dnnlib/`, `torch_utils/`, `training/`,
`legacy.py`) importable. Only convert files you trust. No GPU is needed.

Output: every tensor of `G_ema.state_dict()` under its PyTorch name, as contiguous float32 (the equalised-lr gains are
not baked in), plus metadata: `init_kwargs` and `rendering_kwargs` (JSON, PanoHead's own keys) and
`neural_rendering_resolution`. Weights are never committed to the repository.

Usage:
    python scripts/convert_panohead.py --panohead /path/to/PanoHead \
        --pkl easy-khair-180-gpc0.8-trans10-025000.pkl --out models/panohead.safetensors

Requirements: Python <= 3.11 (PanoHead's dnnlib imports distutils), torch, numpy, scipy, requests, safetensors.
"""

import argparse
import json
import sys


def to_jsonable(value):
    """init_kwargs/rendering_kwargs hold EasyDicts, tuples and numbers; anything else becomes its string."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--panohead", required=True, help="path of a PanoHead checkout (put on sys.path)")
    parser.add_argument("--pkl", required=True, help="PanoHead network pickle")
    parser.add_argument("--out", required=True, help="output .safetensors")
    parser.add_argument("--key", default="G_ema", help="which network of the pickle (default G_ema)")
    args = parser.parse_args()

    sys.path.insert(0, args.panohead)
    import torch  # noqa: E402
    from safetensors.torch import save_file  # noqa: E402
    import dnnlib  # noqa: E402  (PanoHead's)
    import legacy  # noqa: E402  (PanoHead's)

    with dnnlib.util.open_url(args.pkl) as f:
        G = legacy.load_network_pkl(f)[args.key]
    G = G.eval().requires_grad_(False).cpu()
    tensors = {name: t.detach().to(torch.float32).contiguous().clone() for name, t in G.state_dict().items()}
    metadata = {
        "init_kwargs": json.dumps(to_jsonable(getattr(G, "init_kwargs", {}))),
        "rendering_kwargs": json.dumps(to_jsonable(getattr(G, "rendering_kwargs", {}))),
        "neural_rendering_resolution": str(int(getattr(G, "neural_rendering_resolution", 64))),
        "source": str(args.pkl),
    }
    save_file(tensors, args.out, metadata=metadata)
    count = sum(t.numel() for t in tensors.values())
    print(f"wrote {args.out}: {len(tensors)} tensors, {count:,} values")


if __name__ == "__main__":
    main()
