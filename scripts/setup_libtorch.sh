#!/usr/bin/env bash
# Assemble a CPU-only libtorch 2.13.0 for the `tch` crate (0.26, feature `torch`) from PyPI wheels, without the
# ~4 GB CUDA stack (see ../shared/notes/tch_libtorch.md). Usage: scripts/setup_libtorch.sh DEST [CACHE]
# Registry packages only: `pip download --no-deps` of three pinned, hash-checked wheels into CACHE (kept, so a
# rerun downloads nothing), then only the headers and five shared libraries are unzipped into DEST.
# Idempotent: exits at once when DEST/build-version already says 2.13.0.
set -euo pipefail
DEST=${1:?usage: setup_libtorch.sh DEST [CACHE]}
CACHE=${2:-$DEST.wheels}
TORCH_VER=2.13.0   # must equal torch-sys's TORCH_VERSION (tch 0.26.0 -> 2.13.0)
if [ "$(cat "$DEST/build-version" 2>/dev/null)" = "$TORCH_VER" ]; then
  echo "setup: libtorch $TORCH_VER already in $DEST"; exit 0
fi
mkdir -p "$CACHE"
REQ=$(mktemp -d)
trap 'rm -rf "$REQ"' EXIT
# torch 2.13.0's libtorch_cpu.so has DT_NEEDED on libcudart.so.13 and libcupti.so.13 (versions pinned by
# torch 2.13.0 -> cuda-toolkit 13.0.3); nothing else from CUDA. They load fine without a GPU or driver.
cat > "$REQ/torch.txt" <<REQS
torch==$TORCH_VER --hash=sha256:60fcdcb2f3876e21146cb4524ef06397d727ca9ad5f020818547e25075fe3cb7
REQS
cat > "$REQ/cuda.txt" <<REQS
nvidia-cuda-runtime==13.0.96 --hash=sha256:7f82250d7782aa23b6cfe765ecc7db554bd3c2870c43f3d1821f1d18aebf0548
nvidia-cuda-cupti==13.0.85 --hash=sha256:4eb01c08e859bf924d222250d2e8f8b8ff6d3db4721288cf35d14252a4d933c8
REQS
PIP="python3 -m pip download --quiet --no-deps --no-cache-dir --require-hashes --only-binary=:all: -d $CACHE"
# The cp311 manylinux_2_28 torch wheel (the hash above) whatever python3 runs pip; libtorch_cpu.so itself does
# not depend on the Python version. pip skips a wheel already in CACHE when its hash matches.
$PIP --python-version 3.11 --implementation cp --abi cp311 --platform manylinux_2_28_x86_64 -r "$REQ/torch.txt"
$PIP -r "$REQ/cuda.txt"
rm -rf "$DEST.tmp"; mkdir -p "$DEST.tmp/lib" "$DEST.tmp/include"
python3 - "$CACHE" "$DEST.tmp" "$TORCH_VER" <<'PY'
import glob, os, shutil, sys, zipfile
whl, dest, ver = sys.argv[1], sys.argv[2], sys.argv[3]
libs = {"libtorch_cpu.so", "libc10.so", "libgomp.so.1", "libcudart.so.13", "libcupti.so.13"}
wheels = [w for w in glob.glob(os.path.join(whl, "*.whl"))
          if not os.path.basename(w).startswith("torch-") or os.path.basename(w).startswith(f"torch-{ver}-")]
for w in wheels:
    with zipfile.ZipFile(w) as z:
        for info in z.infolist():
            n = info.filename
            if n.endswith("/"):
                continue
            if n.startswith("torch/include/"):
                out = os.path.join(dest, "include", n[len("torch/include/"):])
            elif "/lib/" in n and os.path.basename(n) in libs:
                out = os.path.join(dest, "lib", os.path.basename(n))
            else:
                continue
            os.makedirs(os.path.dirname(out), exist_ok=True)
            with z.open(info) as src, open(out, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            if "/lib/" in n:
                os.chmod(out, 0o755)
PY
for f in libtorch_cpu.so libc10.so libgomp.so.1 libcudart.so.13 libcupti.so.13; do
  [ -f "$DEST.tmp/lib/$f" ] || { echo "setup: libtorch: missing $f" >&2; exit 1; }
done
# torch-sys always passes -ltorch. The wheel's libtorch.so only drags in libtorch_cuda.so (and all of CUDA), so
# give the linker a script instead.
echo 'INPUT(libtorch_cpu.so)' > "$DEST.tmp/lib/libtorch.so"
echo "$TORCH_VER" > "$DEST.tmp/build-version"   # lets torch-sys check the version
rm -rf "$DEST"; mv "$DEST.tmp" "$DEST"
echo "setup: libtorch $TORCH_VER in $DEST ($(du -sh "$DEST" | cut -f1))"
