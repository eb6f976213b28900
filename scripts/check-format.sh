#!/usr/bin/env bash
# Every C++ source of the project matches .clang-format (clang-format 14, Debian's).
# Exit 1 with the list of files that do not; fix them with
#   clang-format -i FILE...
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
command -v clang-format >/dev/null || { echo "check-format: clang-format not found (scripts/setup.sh installs it)"; exit 1; }
bad=()
while IFS= read -r -d '' f; do
  clang-format --dry-run -Werror "$f" >/dev/null 2>&1 || bad+=("$f")
done < <(find apps bench include src tests -type f \( -name '*.cpp' -o -name '*.hpp' -o -name '*.cc' -o -name '*.h' \) -print0 | sort -z)
if [ ${#bad[@]} -gt 0 ]; then
  echo "check-format: ${#bad[@]} file(s) do not match .clang-format; run: clang-format -i ${bad[*]}"
  exit 1
fi
echo "check-format: every C++ source matches .clang-format"
