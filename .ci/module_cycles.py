#!/usr/bin/env python3
"""Fails if the modules of a Rust crate import each other in a cycle.

A module is a file (`a/b.rs` or `a/b/mod.rs` is `a::b`). An edge a -> b is a `crate::b…`
or `super::…` path in a's non-test code that names module b (or an item in it). A module
and its own submodules are one unit, so parent <-> child paths are not edges. Test code
(from the first `#[cfg(test)]`) is left out: tests may reach anywhere.

Usage: module_cycles.py SRC_DIR [SRC_DIR ...]
"""

import os
import re
import sys
from collections import defaultdict


def modules(root):
    found = {}
    for dirpath, _, names in os.walk(root):
        for name in names:
            if not name.endswith(".rs"):
                continue
            path = os.path.join(dirpath, name)
            parts = os.path.relpath(path, root)[:-3].split(os.sep)
            if parts[-1] == "mod":
                parts = parts[:-1]
            if parts in (["lib"], ["main"]):
                continue
            found["::".join(parts)] = path
    return found


def resolve(found, path):
    """The longest prefix of `path` that is a module."""
    parts = [p for p in path.split("::") if p]
    for n in range(len(parts), 0, -1):
        candidate = "::".join(parts[:n])
        if candidate in found:
            return candidate
    return None


def related(a, b):
    return a == b or a.startswith(b + "::") or b.startswith(a + "::")


def edges(found):
    out = defaultdict(set)
    for module, path in found.items():
        text = open(path, encoding="utf-8").read()
        cut = text.find("#[cfg(test)]")
        if cut >= 0:
            text = text[:cut]
        parent = "::".join(module.split("::")[:-1])
        targets = []
        for group in re.finditer(r"crate::((?:[a-z_0-9]+::)*)\{([^}]*)\}", text, re.S):
            for item in group.group(2).split(","):
                item = item.strip().split(" ")[0]
                targets.append(group.group(1) if item in ("", "self") else group.group(1) + item)
        targets += re.findall(r"crate::([a-z_0-9]+(?:::[A-Za-z_0-9]+)*)", text)
        targets += [(parent + "::" if parent else "") + m for m in re.findall(r"\bsuper::([a-z_0-9]+)", text)]
        for t in targets:
            target = resolve(found, t)
            if target and not related(module, target):
                out[module].add(target)
    return out


def cycles(nodes, graph):
    """Strongly connected components of more than one module (Tarjan)."""
    sys.setrecursionlimit(10_000)
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return found


def main(roots):
    failed = False
    for root in roots:
        found = modules(root)
        graph = edges(found)
        bad = cycles(found, graph)
        for component in bad:
            failed = True
            print(f"{root}: import cycle among {', '.join(component)}")
            for m in component:
                print(f"    {m} -> {', '.join(sorted(t for t in graph[m] if t in component))}")
        if not bad:
            print(f"{root}: {len(found)} modules, no import cycle")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["src"]))
