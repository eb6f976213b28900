#!/usr/bin/env python3
"""Checks the AMD GPU code objects that a HIP build of kdem carries.

    python3 scripts/check-code-objects.py BINARY GFX...

hipcc (-fno-gpu-rdc, as Kokkos 3.4 builds) embeds one clang offload bundle per
translation unit with device code in the binary's .hip_fatbin section; each bundle
lists its entries by target ("hipv4-amdgcn-amd-amdhsa--gfx90a"). This reads that
section (objcopy) and walks every bundle, so a translation unit compiled without
one of the wanted architectures is found, not only the first bundle (which is all
that clang-offload-bundler --list reads). Exit 0 when every bundle holds every
GFX named, 1 when one lacks one (named), 2 on bad input.
"""
import struct
import subprocess
import sys
import tempfile

MAGIC = b"__CLANG_OFFLOAD_BUNDLE__"


def fatbin_section(binary):
    with tempfile.NamedTemporaryFile() as out:
        cmd = ["objcopy", "-O", "binary", "--only-section=.hip_fatbin", binary, out.name]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"check-code-objects: objcopy could not read {binary}: {done.stderr.strip()}")
        return open(out.name, "rb").read()


def bundles(data):
    """(offset, [target ids]) of every offload bundle in data."""
    found, at = [], data.find(MAGIC)
    while at >= 0:
        pos = at + len(MAGIC)
        (count,) = struct.unpack_from("<Q", data, pos)
        pos += 8
        targets = []
        for _ in range(count):
            _offset, _size, id_len = struct.unpack_from("<QQQ", data, pos)
            pos += 24
            targets.append(data[pos:pos + id_len].decode("ascii", "replace"))
            pos += id_len
        found.append((at, targets))
        at = data.find(MAGIC, pos)
    return found


def main():
    if len(sys.argv) < 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    binary, wanted = sys.argv[1], sys.argv[2:]
    found = bundles(fatbin_section(binary))
    if not found:
        print(f"check-code-objects: {binary} has no HIP offload bundle (not a HIP build?)", file=sys.stderr)
        return 1
    missing = 0
    archs = set()
    for offset, targets in found:
        gfx = {t.rsplit("--", 1)[-1] for t in targets if "amdgcn" in t}
        archs |= gfx
        lacking = [g for g in wanted if g not in gfx]
        if lacking:
            missing += 1
            print(f"check-code-objects: bundle at {offset:#x} lacks {', '.join(lacking)} (has {sorted(gfx)})",
                  file=sys.stderr)
    print(f"check-code-objects: {binary}: {len(found)} offload bundles, architectures {' '.join(sorted(archs))}"
          f"; {len(found) - missing} of {len(found)} hold every one of {' '.join(wanted)}")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
