#!/usr/bin/env bash
# Assemble a libtorch 2.13.0 for the `tch` crate (0.26, feature `torch`) from PyPI wheels (see
# ../shared/notes/tch_libtorch.md). Registry packages only: `pip download --no-deps` of pinned, hash-checked wheels
# into CACHE (default DEST.wheels; kept, so a rerun downloads nothing), unzipped into DEST.tmp, then moved to DEST.
# Afterwards: export LIBTORCH=DEST LD_LIBRARY_PATH=DEST/lib (or bake an rpath in, as build.rs does).
#
#   scripts/setup_libtorch.sh DEST [CACHE]          CPU only, without the ~4 GB CUDA stack: three wheels (540 MB);
#       only the headers and five shared libraries go into DEST (486 MB), and DEST/lib/libtorch.so is a linker
#       script for libtorch_cpu.so. Idempotent: exits at once when DEST/build-version already says 2.13.0.
#   scripts/setup_libtorch.sh --cuda DEST [CACHE]   CUDA 13.0: the same torch wheel (PyPI's is the CUDA build) plus
#       the 14 NVIDIA runtime wheels libtorch_cuda.so needs (2.5 GB download in all, 3.6 GiB DEST): all headers, the
#       real libtorch.so and every shared library of torch/lib and nvidia/*/lib, flattened into DEST/lib; then checks
#       that every DT_NEEDED resolves in DEST/lib or to the C/C++ runtime. libcuda.so.1 (and libnvidia-ml.so.1,
#       which is dlopen()ed) are the NVIDIA driver's, on the GPU machine, and are not shipped. Idempotent: exits at
#       once when DEST/build-version says 2.13.0 and DEST/lib/libtorch_cuda.so exists (a CPU DEST gets replaced).
#       A binary only sees the GPU if libtorch_cuda.so is really loaded, and the linker's --as-needed drops it (no
#       symbol of it is referenced), so the crate linking tch must pass -Wl,--no-as-needed,-ltorch_cuda,--as-needed
#       from its build.rs when $LIBTORCH/lib/libtorch_cuda.so exists.
set -euo pipefail
CUDA=0
if [ "${1:-}" = "--cuda" ]; then CUDA=1; shift; fi
DEST=${1:?usage: setup_libtorch.sh [--cuda] DEST [CACHE]}
CACHE=${2:-$DEST.wheels}
TORCH_VER=2.13.0   # must equal torch-sys's TORCH_VERSION (tch 0.26.0 -> 2.13.0)
if [ "$(cat "$DEST/build-version" 2>/dev/null)" = "$TORCH_VER" ]; then
  if [ "$CUDA" = 0 ]; then echo "setup: libtorch $TORCH_VER already in $DEST"; exit 0; fi
  if [ -f "$DEST/lib/libtorch_cuda.so" ]; then echo "setup: CUDA libtorch $TORCH_VER already in $DEST"; exit 0; fi
fi
if [ "$CUDA" = 1 ]; then
  command -v readelf >/dev/null || { echo "setup: libtorch: --cuda needs readelf (binutils) for its check" >&2; exit 1; }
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
if [ "$CUDA" = 1 ]; then
  # torch 2.13.0's Requires-Dist for Linux, resolved for x86_64 (`pip install --dry-run --report`): cuda-toolkit
  # [cublas,cudart,cufft,cufile,cupti,curand,cusolver,cusparse,nvjitlink,nvrtc,nvtx]==13.0.3, which pins each of
  # these with ==X.* (nvidia-nvjitlink only with >=13.0.88,<14: pinned here at 13.0.88, the one of CUDA 13.0.3,
  # where pip would take the newest 13.x), plus nvidia-cudnn-cu13, -cusparselt-cu13, -nccl-cu13, -nvshmem-cu13.
  # Left out: nvidia-nvtx (only libnvtx3interop.so.1, which nothing NEEDs or names; torch uses header-only NVTX3),
  # triton, cuda-bindings, cuda-pathfinder and the pure-Python deps.
  cat >> "$REQ/cuda.txt" <<REQS
nvidia-cuda-nvrtc==13.0.88 --hash=sha256:ad9b6d2ead2435f11cbb6868809d2adeeee302e9bb94bcf0539c7a40d80e8575
nvidia-cublas==13.1.1.3 --hash=sha256:37936a16db8fe4ac1f065c2139360608a543a09275cb1a1af612e08cfa065436
nvidia-cufft==12.0.0.61 --hash=sha256:6c44f692dce8fd5ffd3e3df134b6cdb9c2f72d99cf40b62c32dde45eea9ddad3
nvidia-cufile==1.15.1.6 --hash=sha256:08a3ecefae5a01c7f5117351c64f17c7c62efa5fffdbe24fc7d298da19cd0b44
nvidia-curand==10.4.0.35 --hash=sha256:1aee33a5da6e1db083fe2b90082def8915f30f3248d5896bcec36a579d941bfc
nvidia-cusolver==12.0.4.66 --hash=sha256:0a759da5dea5c0ea10fd307de75cdeb59e7ea4fcb8add0924859b944babf1112
nvidia-cusparse==12.6.3.3 --hash=sha256:2b3c89c88d01ee0e477cb7f82ef60a11a4bcd57b6b87c33f789350b59759360b
nvidia-nvjitlink==13.0.88 --hash=sha256:13a74f429e23b921c1109976abefacc69835f2f433ebd323d3946e11d804e47b
nvidia-cudnn-cu13==9.20.0.48 --hash=sha256:0c45dd8eeb50b603f07995b1b300c62ffe6a1980482b82b3bcf94a4ca9d49304
nvidia-cusparselt-cu13==0.8.1 --hash=sha256:786ce87568c303fadb5afcc7102d454cd3040d75f6f8626f5db460d1871f4dd0
nvidia-nccl-cu13==2.29.7 --hash=sha256:edd81538446786ec3b73972543e53bb43bcaf0bfc8ef76cb679fcc390ffe136d
nvidia-nvshmem-cu13==3.4.5 --hash=sha256:290f0a2ee94c9f3687a02502f3b9299a9f9fe826e6d0287ee18482e78d495b80
REQS
fi
PIP="python3 -m pip download --quiet --no-deps --no-cache-dir --require-hashes --only-binary=:all: -d $CACHE"
# The cp311 manylinux_2_28 torch wheel (the hash above) whatever python3 runs pip; libtorch_cpu.so itself does
# not depend on the Python version (the NVIDIA wheels are py3-none). pip skips a wheel already in CACHE when its
# hash matches.
$PIP --python-version 3.11 --implementation cp --abi cp311 --platform manylinux_2_28_x86_64 -r "$REQ/torch.txt"
$PIP -r "$REQ/cuda.txt"
rm -rf "$DEST.tmp"; mkdir -p "$DEST.tmp/lib" "$DEST.tmp/include"
if [ "$CUDA" = 1 ]; then
  # Optional plugins left out because they NEED libraries of a cluster stack we do not ship (MPI, PMIx, OpenSHMEM,
  # rdma-core/mlx5, libfabric, UCX); libcufile and libnvshmem_host dlopen() them only when so configured, and
  # single-node NVSHMEM keeps its uid/pmi bootstraps and ibrc transport.
  python3 - "$CACHE" "$DEST.tmp" "$REQ/torch.txt" "$REQ/cuda.txt" <<'PY'
import glob, os, re, shutil, sys, zipfile
cache, dest, reqs = sys.argv[1], sys.argv[2], sys.argv[3:]
skip = {"libcufile_rdma.so.1", "nvshmem_bootstrap_mpi.so.3", "nvshmem_bootstrap_pmix.so.3",
        "nvshmem_bootstrap_shmem.so.3", "nvshmem_transport_ibdevx.so.3", "nvshmem_transport_ibgda.so.3",
        "nvshmem_transport_libfabric.so.3", "nvshmem_transport_ucx.so.3"}
so = re.compile(r"^(torch/lib|nvidia/[^/]+/lib)/[^/]+\.so(\.[0-9]+)*$")
origin = {}
for req in reqs:
    for line in open(req):
        name, ver = line.split()[0].split("==")
        found = glob.glob(os.path.join(cache, f"{name.replace('-', '_')}-{ver}-*.whl"))
        if len(found) != 1:
            sys.exit(f"setup: libtorch: expected one {name} {ver} wheel in {cache}, found {len(found)}")
        with zipfile.ZipFile(found[0]) as z:
            for info in z.infolist():
                n = info.filename
                if n.startswith("torch/include/") and not n.endswith("/"):
                    out = os.path.join(dest, "include", n[len("torch/include/"):])
                elif so.match(n) and os.path.basename(n) not in skip:
                    base = os.path.basename(n)
                    if base in origin:
                        sys.exit(f"setup: libtorch: {base} is in both {origin[base]} and {found[0]}")
                    origin[base] = found[0]
                    out = os.path.join(dest, "lib", base)
                else:
                    continue
                os.makedirs(os.path.dirname(out), exist_ok=True)
                with z.open(info) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
                if out.startswith(os.path.join(dest, "lib")):
                    os.chmod(out, 0o755)
PY
  for f in libtorch.so libtorch_cpu.so libtorch_cuda.so libc10.so libc10_cuda.so libcudart.so.13 libcudnn.so.9; do
    [ -f "$DEST.tmp/lib/$f" ] || { echo "setup: libtorch: missing $f" >&2; exit 1; }
  done
  # Completeness: each DT_NEEDED of each library must be in DEST/lib or be one of the C/C++ runtime libraries
  # found by the system's loader (glibc, libstdc++, libgcc_s, and zlib, which cuDNN needs and every Debian/Ubuntu
  # has). The one exception is libcuda.so.1, the NVIDIA driver (libcaffe2_nvrtc.so NEEDs it; everything else
  # dlopen()s it), which only the GPU machine has.
  SYSLIBS=" libc.so.6 libm.so.6 libdl.so.2 librt.so.1 libpthread.so.0 libutil.so.1 ld-linux-x86-64.so.2 libstdc++.so.6 libgcc_s.so.1 libz.so.1 "
  LDCACHE=$(PATH=$PATH:/usr/sbin:/sbin ldconfig -p)
  bad=0
  for f in "$DEST.tmp"/lib/*; do
    for n in $(readelf -d "$f" | sed -n 's/.*(NEEDED).*\[\(.*\)\]$/\1/p'); do
      if [ -f "$DEST.tmp/lib/$n" ] || [ "$n" = libcuda.so.1 ]; then continue; fi
      case "$SYSLIBS" in
        *" $n "*) grep -q "^[[:space:]]*$n " <<<"$LDCACHE" && continue
                  echo "setup: libtorch: $(basename "$f") needs $n, a system library not on this machine" >&2 ;;
        *) echo "setup: libtorch: $(basename "$f") needs $n, which is neither in $DEST/lib nor a system library" >&2 ;;
      esac
      bad=1
    done
  done
  [ "$bad" = 0 ] || { echo "setup: libtorch: incomplete CUDA libtorch left in $DEST.tmp" >&2; exit 1; }
  echo "setup: libtorch: every DT_NEEDED of the $(ls "$DEST.tmp/lib" | wc -l) libraries resolves (libcuda.so.1 is the driver's)"
  echo "$TORCH_VER" > "$DEST.tmp/build-version"   # lets torch-sys check the version
  rm -rf "$DEST"; mv "$DEST.tmp" "$DEST"
  echo "setup: CUDA libtorch $TORCH_VER in $DEST ($(du -sh "$DEST" | cut -f1))"
  exit 0
fi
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
