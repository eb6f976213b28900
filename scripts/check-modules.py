#!/usr/bin/env python3
"""The module rule of docs/architecture.md: a source or header of a module includes
only its own headers and those of the modules it links (directly or through
them). Exit 1 naming every include that reaches upward or sideways."""
import re
import sys
from pathlib import Path

# module: (public headers in include/kdem/, source paths under src/, modules it links)
MODULES = {
    "io": (["errors", "io", "h5", "durable", "memory", "snapshot", "progress", "scripts", "runtime_info"], ["io/"],
           []),
    "scene": (["scene", "types", "stability"], ["scene/"], ["io"]),
    "cluster": (["cluster"], ["cluster/"], ["io"]),
    "lammps": (["lammps_atoms", "lammps_input", "lammps_scene"], ["lammps/"], ["scene"]),
    "analysis": (["analysis", "fits", "seed_errors", "stress"], ["analysis/"], ["scene"]),
    "study_spec": (["study"], ["study/study_spec.cpp", "study/study_analysis.cpp", "study/study_analysis.hpp",
                    "study/study_report.cpp", "study/study_names.hpp", "study/run_h5.hpp"],
                   ["scene", "analysis"]),
    "accuracy_spec": (["accuracy", "reference"], ["accuracy/accuracy_config.cpp", "accuracy/reference.cpp"],
                      ["scene"]),
    "core": (["engine", "particles", "exec_space", "compat", "run"], ["core/"], ["scene"]),
    "hopper": (["hopper"], ["hopper/"], ["core", "analysis"]),
    "study": ([], ["study/study.cpp", "study/plan.cpp", "study/status.cpp", "study/status.hpp"], ["hopper", "study_spec", "cluster"]),
    "accuracy": ([], ["accuracy/accuracy.cpp"], ["hopper", "accuracy_spec"]),
    "lammps_run": (["lammps_run"], ["lammps_run/"], ["lammps", "core"]),
}


def below(module):
    """The module and every module it links, transitively."""
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(MODULES[m][2])
    return seen


def owner_of_source(rel):
    """The module of a path under src/ (the longest matching prefix)."""
    best = None
    for m, (_, paths, _) in MODULES.items():
        for p in paths:
            if rel == p or (p.endswith("/") and rel.startswith(p)):
                if best is None or len(p) > len(best[1]):
                    best = (m, p)
    return best[0] if best else None


# Generated into the build tree (cmake/build_config.hpp.in): any module may include it.
GENERATED = {"build_config.hpp"}


def owner_of_include(inc, module=None):
    if inc in GENERATED:
        return module
    if inc.startswith("kdem/"):
        name = inc[len("kdem/"):-len(".hpp")]
        for m, (headers, _, _) in MODULES.items():
            if name in headers:
                return m
        return None
    return owner_of_source(inc)


def main():
    root = Path(__file__).resolve().parent.parent
    files = [(p, "include/" + str(p.relative_to(root / "include"))) for p in (root / "include" / "kdem").glob("*.hpp")]
    files += [(p, str(p.relative_to(root / "src"))) for p in (root / "src").rglob("*") if p.suffix in (".cpp", ".hpp")]
    bad = []
    for path, rel in sorted(files, key=lambda f: f[1]):
        module = owner_of_include(rel[len("include/"):]) if rel.startswith("include/") else owner_of_source(rel)
        if module is None:
            bad.append(f"{rel}: belongs to no module (add it to scripts/check-modules.py and docs/architecture.md)")
            continue
        allowed = below(module)
        for n, line in enumerate(path.read_text().splitlines(), 1):
            m = re.match(r'\s*#\s*include\s+"([^"]+)"', line)
            if not m:
                continue
            target = owner_of_include(m.group(1), module)
            if target is None:
                bad.append(f"{rel}:{n}: includes \"{m.group(1)}\", which belongs to no module")
            elif target not in allowed:
                bad.append(f"{rel}:{n}: module {module} includes \"{m.group(1)}\" of module {target}, "
                           f"which it does not link (it links: {', '.join(sorted(allowed - {module})) or 'nothing'})")
    if bad:
        print("check-modules: includes against the module map (docs/architecture.md):")
        print("\n".join("  " + b for b in bad))
        return 1
    print(f"check-modules: {len(files)} files include only their own modules and those below them")
    return 0


if __name__ == "__main__":
    sys.exit(main())
