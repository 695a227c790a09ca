"""Generate the Python gRPC stubs from ``proto/rocksupport/v1/*.proto`` (``make proto``).

The stubs (``*_pb2.py``, ``*_pb2.pyi``, ``*_pb2_grpc.py``) are committed next to the
``.proto`` files and import each other as ``rocksupport.v1.<name>_pb2``; a test checks
that regenerating them changes nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROTO_ROOT = ROOT / "proto"


def proto_files(proto_root: Path = PROTO_ROOT) -> list[Path]:
    return sorted((proto_root / "rocksupport" / "v1").glob("*.proto"))


def generate(out_root: Path = PROTO_ROOT, proto_root: Path = PROTO_ROOT) -> list[Path]:
    """Run grpc_tools.protoc; return the generated files (under ``out_root``)."""
    import grpc_tools
    from grpc_tools import protoc

    files = proto_files(proto_root)
    if not files:
        raise RuntimeError(f"no .proto files under {proto_root}")
    well_known = Path(grpc_tools.__file__).parent / "_proto"
    out_root.mkdir(parents=True, exist_ok=True)
    args = ["grpc_tools.protoc", f"-I{proto_root}", f"-I{well_known}",
            f"--python_out={out_root}", f"--pyi_out={out_root}", f"--grpc_python_out={out_root}"]
    args += [str(f.relative_to(proto_root)) for f in files]
    rc = protoc.main(args)
    if rc != 0:
        raise RuntimeError(f"protoc failed with exit code {rc}")
    out = []
    for f in files:
        stem = f.relative_to(proto_root).with_suffix("")
        for suffix in ("_pb2.py", "_pb2.pyi", "_pb2_grpc.py"):
            out.append(out_root / f"{stem}{suffix}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=PROTO_ROOT, help="output root (default: proto/)")
    args = p.parse_args(argv)
    for f in generate(args.out):
        print(f"wrote {f.relative_to(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
