#!/usr/bin/env bash
# kdem set-up: installs every dependency from Debian's packages and provides an
# OpenMP Kokkos in a project-local prefix (.deps/kokkos), built from Debian's own
# trilinos source package. Re-running is cheap: installed pieces are reused.
#
#   bash scripts/setup.sh          the OpenMP set-up
#   bash scripts/setup.sh --cuda   also Debian's CUDA 11.8 toolkit (non-free) and a
#                                  CUDA Kokkos in .deps/kokkos-cuda (docs/gpu.md)
#   bash scripts/setup.sh --hip    also Debian's ROCm 5.2.3 (hipcc, main archive) and a
#                                  HIP Kokkos in .deps/kokkos-hip (docs/gpu.md)
#
# Environment:
#   KDEM_KOKKOS_ROOT   use this Kokkos install instead of building one (skips the build)
#   KDEM_SKIP_APT=1    do not call apt-get (dependencies already present)
#   KDEM_CUDA_ARCH     the Kokkos architecture of the CUDA build (default AMPERE80:
#                      native on A100, PTX compiled at load time on H100/H200)
#   KDEM_HIP_ARCH      the AMD GPUs of the HIP build, gfx names (default "gfx90a gfx908":
#                      MI200 and MI100); Kokkos 3.4.1 itself always adds gfx908
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
prefix="$root/.deps/kokkos"
log() { printf '[kdem setup] %s\n' "$*" >&2; }
die() { printf '[kdem setup] error: %s\n' "$*" >&2; exit 1; }

cuda=0 hip=0
for arg in "$@"; do
  case "$arg" in
    --cuda) cuda=1 ;;
    --hip) hip=1 ;;
    *) die "unknown argument '$arg' (scripts/setup.sh takes --cuda, --hip or nothing)" ;;
  esac
done

as_root=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || die "not root and no sudo: install the packages listed in scripts/setup.sh by hand, then rerun with KDEM_SKIP_APT=1"
  as_root="sudo"
fi

packages=(build-essential cmake pkg-config xz-utils dpkg-dev
          libeigen3-dev libhdf5-dev zlib1g-dev hdf5-tools libcli11-dev libgtest-dev
          libtomlplusplus-dev nlohmann-json3-dev
          python3 python3-numpy python3-matplotlib python3-h5py
          lammps openmpi-bin libopenmpi-dev clang-format
          clang-14 libclang-rt-14-dev)  # clang-14 and libFuzzer: scripts/fuzz.sh

if [ "${KDEM_SKIP_APT:-0}" != 1 ]; then
  missing=()
  for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    log "installing: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    $as_root apt-get update -qq
    $as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    log "Debian packages already installed"
  fi
fi

# The Debian archive address is taken from this machine's own apt sources, so the
# repository names no mirror. deb822 (.sources) and one-line (.list) formats.
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
find_archive_uri() {
  local f uri=""
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -f "$f" ] || continue
    uri=$(awk -v cn="$codename" '
        BEGIN { RS=""; FS="\n" }
        { u=""; s=""; t="";
          for (i = 1; i <= NF; i++) {
            if ($i ~ /^URIs:/)   { u = $i; sub(/^URIs:[ \t]*/, "", u) }
            if ($i ~ /^Suites:/) { s = " " $i " " }
            if ($i ~ /^Types:/)  { t = $i } }
          if (t ~ /deb/ && s ~ (" " cn " ")) { split(u, a, " "); print a[1]; exit } }' "$f")
    [ -n "$uri" ] && { echo "$uri"; return; }
  done
  cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null |
    awk -v cn="$codename" '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i !~ /^\[/ && $i !~ /\]$/) { if ($(i+1) == cn) { print $i; exit } break } }'
}
archive_uri=""
archive() {
  if [ -z "$archive_uri" ]; then
    archive_uri=$(find_archive_uri)
    [ -n "$archive_uri" ] || die "no Debian archive for '$codename' found in /etc/apt/sources.list{,.d}; set KDEM_KOKKOS_ROOT to an installed Kokkos instead"
    log "Debian archive from apt sources: $archive_uri"
  fi
}

work=$(mktemp -d "${TMPDIR:-/tmp}/kdem-kokkos.XXXXXX")
trap 'rm -rf "$work"' EXIT
keyring=/usr/share/keyrings/debian-archive-keyring.gpg
signed=""; [ -f "$keyring" ] && signed="[signed-by=$keyring] "
# apt with a project-local source list and its own index folder (one per NAME),
# so the machine's apt configuration is never changed.
apt_sources() {  # NAME LINE: the source list of NAME
  mkdir -p "$work/apt-$1/lists/partial"
  printf '%s\n' "$2" > "$work/apt-$1/sources.list"
}
apt_opts() {  # NAME: the apt-get options of NAME's list, in the array `opts`
  opts=(-o "Dir::Etc::SourceList=$work/apt-$1/sources.list" -o "Dir::Etc::SourceParts=/nonexistent"
        -o "Dir::State::Lists=$work/apt-$1/lists" -o "APT::Sandbox::User=root")
}

# Debian's CUDA toolkit (nvcc 11.8) and its host compiler (g++-11) from the
# archive's contrib and non-free components.
debian_nvcc=/usr/lib/nvidia-cuda-toolkit/bin/nvcc
install_cuda_toolkit() {
  if [ -x "$debian_nvcc" ] && command -v g++-11 >/dev/null; then
    log "Debian's CUDA toolkit already installed ($("$debian_nvcc" --version | tail -n 1))"
    return
  fi
  [ "${KDEM_SKIP_APT:-0}" != 1 ] || die "--cuda needs nvidia-cuda-toolkit and nvidia-cuda-toolkit-gcc (Debian non-free), and KDEM_SKIP_APT=1 forbids installing them"
  archive
  apt_sources cuda "deb ${signed}${archive_uri} ${codename} main contrib non-free"
  log "installing nvidia-cuda-toolkit and nvidia-cuda-toolkit-gcc (about 1.6 GB) from contrib/non-free"
  local opts; apt_opts cuda
  $as_root apt-get "${opts[@]}" update -qq
  $as_root env DEBIAN_FRONTEND=noninteractive apt-get "${opts[@]}" install -y -qq --no-install-recommends \
    nvidia-cuda-toolkit nvidia-cuda-toolkit-gcc >/dev/null ||
    die "could not install nvidia-cuda-toolkit from ${codename} non-free"
  [ -x "$debian_nvcc" ] || die "nvidia-cuda-toolkit installed but $debian_nvcc is missing"
}

# packages/kokkos of Debian's trilinos source package, unpacked once per run.
ksrc=""
fetch_kokkos_source() {
  [ -n "$ksrc" ] && return
  archive
  log "fetching the trilinos source index"
  mkdir -p "$work/src"
  apt_sources src "deb-src ${signed}${archive_uri} ${codename} main"
  local opts; apt_opts src
  apt-get "${opts[@]}" -o "Debug::NoLocking=1" update -qq
  (cd "$work/src" && apt-get "${opts[@]}" -o "Debug::NoLocking=1" source --download-only -qq trilinos) ||
    die "could not download Debian's trilinos source package"
  local orig
  orig=$(ls "$work"/src/trilinos_*.orig.tar.* | head -n 1)
  log "extracting packages/kokkos from $(basename "$orig")"
  tar xf "$orig" -C "$work/src" --wildcards '*/packages/kokkos/*'
  ksrc=$(find "$work/src" -maxdepth 3 -type d -path '*/packages/kokkos' | head -n 1)
  [ -n "$ksrc" ] || die "packages/kokkos not found in $(basename "$orig")"
}

# build_kokkos PREFIX WHAT CMAKE_ARGS...: configure, build and install Kokkos;
# PREFIX/.kdem-kokkos-ok marks a complete install (installed paths are absolute,
# so it is installed in place).
build_kokkos() {
  local to=$1 what=$2; shift 2
  fetch_kokkos_source
  log "building Kokkos ($what; core, containers) into $to"
  cmake -S "$ksrc" -B "$work/build-$what" -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_INSTALL_PREFIX="$to" -DCMAKE_CXX_STANDARD=17 \
    -DKokkos_ENABLE_TESTS=OFF -DKokkos_ENABLE_EXAMPLES=OFF \
    -DBUILD_SHARED_LIBS=OFF -DCMAKE_POSITION_INDEPENDENT_CODE=ON "$@" >"$work/configure-$what.log" 2>&1 ||
    { tail -n 30 "$work/configure-$what.log" >&2; die "Kokkos ($what) configure failed"; }
  cmake --build "$work/build-$what" -j "$(nproc)" >"$work/build-$what.log" 2>&1 ||
    { tail -n 30 "$work/build-$what.log" >&2; die "Kokkos ($what) build failed"; }
  rm -rf "$to"
  cmake --install "$work/build-$what" >/dev/null
  touch "$to/.kdem-kokkos-ok"
  log "Kokkos ($what) installed in $to"
}

# Debian's ROCm 5.2.3 (hipcc on clang-15, main archive) and a HIP Kokkos in
# .deps/kokkos-hip. Kokkos 3.4.1 knows no gfx90a (MI200): it builds for VEGA908
# (gfx908) and every other gfx of KDEM_HIP_ARCH is one more --offload-arch, given
# to Kokkos' own sources here and to kdem's by CMake (KDEM_HIP_ARCH, the same list).
hip_archs() {  # the gfx list of KDEM_HIP_ARCH, checked, gfx908 included, sorted
  local a list=()
  for a in ${KDEM_HIP_ARCH:-gfx90a gfx908}; do
    [[ "$a" =~ ^gfx[0-9a-f]+$ ]] || die "KDEM_HIP_ARCH: '$a' is not a gfx name (for example gfx90a)"
    [ -f "/usr/lib/x86_64-linux-gnu/amdgcn/bitcode/oclc_isa_version_${a#gfx}.bc" ] ||
      die "KDEM_HIP_ARCH: ROCm 5.2's device libraries have no $a (docs/gpu.md lists the targets it has)"
    list+=("$a")
  done
  printf '%s\n' "${list[@]}" gfx908 | sort -u | tr '\n' ' ' | sed 's/ $//'
}
setup_hip() {
  local p missing=()
  for p in hipcc libamdhip64-dev rocm-device-libs; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    [ "${KDEM_SKIP_APT:-0}" != 1 ] || die "--hip needs ${missing[*]} (Debian main), and KDEM_SKIP_APT=1 forbids installing them"
    log "installing ${missing[*]} (ROCm 5.2.3 with clang-15, about 1 GB)"
    export DEBIAN_FRONTEND=noninteractive
    $as_root apt-get update -qq
    $as_root apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null ||
      die "could not install ${missing[*]} from Debian's main archive"
  fi
  local archs hip_prefix="$root/.deps/kokkos-hip"
  archs=$(hip_archs)
  if [ -f "$hip_prefix/.kdem-kokkos-ok" ] && grep -qx "$archs" "$hip_prefix/.kdem-hip-arch" 2>/dev/null; then
    log "HIP Kokkos ($archs) already in $hip_prefix"
    return
  fi
  local a offload=""
  for a in $archs; do [ "$a" = gfx908 ] || offload+=" --offload-arch=$a"; done
  build_kokkos "$hip_prefix" HIP -DCMAKE_CXX_COMPILER=hipcc -DKokkos_ENABLE_SERIAL=ON -DKokkos_ENABLE_HIP=ON \
    -DKokkos_ARCH_VEGA908=ON "-DCMAKE_CXX_FLAGS=${offload# }"
  echo "$archs" > "$hip_prefix/.kdem-hip-arch"
}

if [ -n "${KDEM_KOKKOS_ROOT:-}" ]; then
  log "using the Kokkos at KDEM_KOKKOS_ROOT=$KDEM_KOKKOS_ROOT"
elif [ -f "$prefix/.kdem-kokkos-ok" ]; then
  log "OpenMP Kokkos already in $prefix"
else
  build_kokkos "$prefix" OpenMP -DKokkos_ENABLE_SERIAL=ON -DKokkos_ENABLE_OPENMP=ON
fi

[ $hip = 1 ] && setup_hip
[ $cuda = 1 ] || exit 0
install_cuda_toolkit
cuda_prefix="$root/.deps/kokkos-cuda"
cuda_arch=${KDEM_CUDA_ARCH:-AMPERE80}
if [ -f "$cuda_prefix/.kdem-kokkos-ok" ] && grep -qx "$cuda_arch" "$cuda_prefix/.kdem-cuda-arch" 2>/dev/null; then
  log "CUDA Kokkos ($cuda_arch) already in $cuda_prefix"
  exit 0
fi
# Kokkos' nvcc_wrapper runs $CUDA_ROOT/bin/nvcc with NVCC_WRAPPER_DEFAULT_COMPILER
# as host compiler: Debian's nvcc 11.8 and g++-11, never another CUDA on PATH (a
# newer toolkit does not build Kokkos 3.4). Debian's nvcc finds its ptxas and
# fatbinary in /usr/bin through PATH, so /usr/bin goes first.
export CUDA_ROOT=/usr/lib/nvidia-cuda-toolkit NVCC_WRAPPER_DEFAULT_COMPILER=g++-11 PATH="/usr/bin:$PATH"
fetch_kokkos_source
build_kokkos "$cuda_prefix" Cuda -DCMAKE_CXX_COMPILER="$ksrc/bin/nvcc_wrapper" \
  -DKokkos_ENABLE_SERIAL=ON -DKokkos_ENABLE_CUDA=ON -DKokkos_ENABLE_CUDA_LAMBDA=ON \
  "-DKokkos_ARCH_${cuda_arch}=ON" -DCUDAToolkit_ROOT=/usr -DCMAKE_CUDA_COMPILER="$debian_nvcc"
# The compiler kdem's Kokkos sources go through (scripts/build.sh --cuda): the
# installed nvcc_wrapper with the same toolkit and host compiler.
cat > "$cuda_prefix/bin/kdem-nvcc" <<EOF
#!/bin/sh
# nvcc_wrapper with Debian's CUDA 11.8 and g++-11 (written by scripts/setup.sh --cuda)
PATH="/usr/bin:\$PATH" CUDA_ROOT=$CUDA_ROOT NVCC_WRAPPER_DEFAULT_COMPILER=g++-11 exec "$cuda_prefix/bin/nvcc_wrapper" "\$@"
EOF
chmod +x "$cuda_prefix/bin/kdem-nvcc"
echo "$cuda_arch" > "$cuda_prefix/.kdem-cuda-arch"
