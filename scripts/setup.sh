#!/usr/bin/env bash
# kdem set-up: installs every dependency from Debian's packages and provides an
# OpenMP Kokkos in a project-local prefix (.deps/kokkos), built from Debian's own
# trilinos source package. Re-running is cheap: installed pieces are reused.
#
# Environment:
#   KDEM_KOKKOS_ROOT   use this Kokkos install instead of building one (skips the build)
#   KDEM_SKIP_APT=1    do not call apt-get (dependencies already present)
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
prefix="$root/.deps/kokkos"
log() { printf '[kdem setup] %s\n' "$*" >&2; }
die() { printf '[kdem setup] error: %s\n' "$*" >&2; exit 1; }

as_root=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || die "not root and no sudo: install the packages listed in scripts/setup.sh by hand, then rerun with KDEM_SKIP_APT=1"
  as_root="sudo"
fi

packages=(build-essential cmake pkg-config xz-utils dpkg-dev
          libeigen3-dev libhdf5-dev hdf5-tools libcli11-dev libgtest-dev
          libtomlplusplus-dev nlohmann-json3-dev
          python3 python3-numpy python3-matplotlib python3-h5py
          lammps openmpi-bin clang-format)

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

if [ -n "${KDEM_KOKKOS_ROOT:-}" ]; then
  log "using the Kokkos at KDEM_KOKKOS_ROOT=$KDEM_KOKKOS_ROOT"
  exit 0
fi
if [ -f "$prefix/.kdem-kokkos-ok" ]; then
  log "OpenMP Kokkos already in $prefix"
  exit 0
fi

# The Debian archive address is taken from this machine's own apt sources, so the
# repository names no mirror. deb822 (.sources) and one-line (.list) formats.
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
archive_uri=""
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
  [ -n "$uri" ] && { archive_uri=$uri; break; }
done
if [ -z "$archive_uri" ]; then
  archive_uri=$(cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null |
    awk -v cn="$codename" '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i !~ /^\[/ && $i !~ /\]$/) { if ($(i+1) == cn) { print $i; exit } break } }')
fi
[ -n "$archive_uri" ] || die "no Debian archive for '$codename' found in /etc/apt/sources.list{,.d}; set KDEM_KOKKOS_ROOT to an installed Kokkos instead"
log "Debian archive from apt sources: $archive_uri"

work=$(mktemp -d "${TMPDIR:-/tmp}/kdem-kokkos.XXXXXX")
trap 'rm -rf "$work"' EXIT
mkdir -p "$work/lists/partial" "$work/src"
keyring=/usr/share/keyrings/debian-archive-keyring.gpg
opt=""; [ -f "$keyring" ] && opt="[signed-by=$keyring] "
echo "deb-src ${opt}${archive_uri} ${codename} main" > "$work/sources.list"
apt_opts=(-o "Dir::Etc::SourceList=$work/sources.list" -o "Dir::Etc::SourceParts=/nonexistent"
          -o "Dir::State::Lists=$work/lists" -o "Debug::NoLocking=1" -o "APT::Sandbox::User=root")
log "fetching the trilinos source index"
apt-get "${apt_opts[@]}" update -qq
(cd "$work/src" && apt-get "${apt_opts[@]}" source --download-only -qq trilinos) ||
  die "could not download Debian's trilinos source package"
orig=$(ls "$work"/src/trilinos_*.orig.tar.* | head -n 1)
log "extracting packages/kokkos from $(basename "$orig")"
tar xf "$orig" -C "$work/src" --wildcards '*/packages/kokkos/*'
ksrc=$(find "$work/src" -maxdepth 3 -type d -path '*/packages/kokkos' | head -n 1)
[ -n "$ksrc" ] || die "packages/kokkos not found in $(basename "$orig")"

log "building Kokkos (Serial + OpenMP; core, containers) into $prefix"
cmake -S "$ksrc" -B "$work/build" -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_INSTALL_PREFIX="$prefix" -DCMAKE_CXX_STANDARD=17 \
  -DKokkos_ENABLE_SERIAL=ON -DKokkos_ENABLE_OPENMP=ON \
  -DKokkos_ENABLE_TESTS=OFF -DKokkos_ENABLE_EXAMPLES=OFF \
  -DBUILD_SHARED_LIBS=OFF -DCMAKE_POSITION_INDEPENDENT_CODE=ON >"$work/configure.log" 2>&1 ||
  { tail -n 30 "$work/configure.log" >&2; die "Kokkos configure failed"; }
cmake --build "$work/build" -j "$(nproc)" >"$work/build.log" 2>&1 ||
  { tail -n 30 "$work/build.log" >&2; die "Kokkos build failed"; }
rm -rf "$prefix"
cmake --install "$work/build" >/dev/null
touch "$prefix/.kdem-kokkos-ok"
log "Kokkos installed in $prefix"
