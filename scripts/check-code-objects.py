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


class BadInput(Exception):
    """A binary this cannot read (exit 2)."""


def fatbin_section(binary):
    # A folder, not a temporary file: objcopy removes its output when it fails.
    with tempfile.TemporaryDirectory() as folder:
        out = f"{folder}/fatbin"
        cmd = ["objcopy", "-O", "binary", "--only-section=.hip_fatbin", binary, out]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise BadInput(f"objcopy could not read {binary}: {done.stderr.strip()}")
        return open(out, "rb").read()


def bundles(data):
    """(offset, [target ids]) of every offload bundle in data."""
    found, at = [], data.find(MAGIC)
    while at >= 0:
        pos = at + len(MAGIC)
        try:
            (count,) = struct.unpack_from("<Q", data, pos)
            pos += 8
            targets = []
            for _ in range(count):
                _offset, _size, id_len = struct.unpack_from("<QQQ", data, pos)
                pos += 24
                targets.append(data[pos:pos + id_len].decode("ascii", "replace"))
                pos += id_len
        except struct.error:
            raise BadInput(f"the offload bundle at {at:#x} is cut short") from None
        found.append((at, targets))
        at = data.find(MAGIC, pos)
    return found


def main():
    if len(sys.argv) < 3:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    binary, wanted = sys.argv[1], sys.argv[2:]
    try:
        found = bundles(fatbin_section(binary))
    except BadInput as e:
        print(f"check-code-objects: {binary}: {e}", file=sys.stderr)
        return 2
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
