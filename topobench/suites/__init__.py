"""Versioned world suites shipped as data files.

A suite is a named list of worlds built from a *recipe* (generator family,
parameters per world, base seed).  The built worlds ship in
``topobench/suites/data/<name>.json`` and ``manifest.json`` records each
suite's version, world count and the sha256 of its canonical content, so a
published score names exactly the worlds it was measured on.  ``tests`` rebuild
every suite from its recipe and compare hashes; ``python -m topobench.suites``
regenerates the files after a deliberate change (bump ``SUITE_VERSION``).

The manifest also records, per suite, which worlds are *not identifiable*
(:mod:`topobench.identify`): ``minimal_vertices[class]`` maps a world's index
to the size of the smallest map of that hypothesis class (``simple``,
``multigraph``) that predicts the same observations, for every world where
that size is not the world's own, and ``not_unique[class]`` lists the
identifiable worlds that another map of their own size looks exactly like.
Computed once by :func:`write_suites` and stored sparse; the content hashes
cover the worlds only, so they are unchanged by it.

Likewise ``genus`` maps the index of every world whose rotation system is not
planar to its genus (:mod:`topobench.mapping.genus`); every other world's is 0.
Every ``paper-*`` world is planar (a Delaunay graph, ports by angle).  A
competition may declare a suite planar only when each of its worlds is
(:mod:`topobench.competitions`), so the managers' ``planar`` prior is never
applied to a world it would misjudge unless someone asks for it by hand.

World ``i`` of a suite is drawn from ``numpy.random.default_rng([seed, i])``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import WorldError
from ..worlds.world import World, WorldSpec

SUITE_VERSION = "1"
DATA = Path(__file__).parent / "data"


# The generators (scipy) and the genus (numba) are imported when first needed: loading a
# shipped suite reads its JSON and needs neither, and every CLI start registers the suites.
def generate(family: str, seed: int | list[int], **params: Any) -> World:
    from ..worlds.generators import generate as _generate

    return _generate(family, seed, **params)


def world_genus(world: World) -> int:
    from ..mapping.genus import world_genus as _world_genus

    return _world_genus(world)


@dataclass(frozen=True)
class Recipe:
    """How to rebuild a suite: ``params[i]`` are world ``i``'s generator parameters."""

    family: str
    seed: int
    params: tuple[tuple[tuple[str, Any], ...], ...]

    def build(self, name: str) -> list[World]:
        return [
            generate(self.family, [self.seed, i], name=f"{name}/{i}", **dict(p))
            for i, p in enumerate(self.params)
        ]

    def to_json(self) -> dict[str, Any]:
        return {"family": self.family, "seed": self.seed, "params": [dict(p) for p in self.params]}


def _same(count: int, **params: Any) -> tuple[tuple[tuple[str, Any], ...], ...]:
    return tuple(tuple(sorted(params.items())) for _ in range(count))


def _each(rows: list[dict[str, Any]]) -> tuple[tuple[tuple[str, Any], ...], ...]:
    return tuple(tuple(sorted(r.items())) for r in rows)


def _builtin_recipes() -> dict[str, Recipe]:
    r: dict[str, Recipe] = {}
    for k, ratio in enumerate((1.2, 1.4, 1.6, 1.8, 2.0)):
        r[f"paper-10-{ratio}"] = Recipe("delaunay", 1000 + k, _same(100, n=10, ratio=ratio))
    for k, ratio in enumerate((1.2, 1.4, 1.6)):
        r[f"paper-30-{ratio}"] = Recipe("delaunay", 3000 + k, _same(100, n=30, ratio=ratio))
    # Fig. 13's graph sizes between the paper's 10 and 30 nodes and beyond
    r["paper-20-1.2"] = Recipe("delaunay", 2000, _same(100, n=20, ratio=1.2))
    r["paper-40-1.2"] = Recipe("delaunay", 4000, _same(100, n=40, ratio=1.2))
    r["paper-50-1.2"] = Recipe("delaunay", 5000, _same(10, n=50, ratio=1.2))
    # the scale competition's: beyond the paper's sizes, 100 worlds each (their own seeds, so
    # paper-50-1.2 keeps its ten worlds and its hash)
    r["scale-50-1.2"] = Recipe("delaunay", 15000, _same(100, n=50, ratio=1.2))
    r["scale-100-1.2"] = Recipe("delaunay", 20000, _same(100, n=100, ratio=1.2))
    r["hard-cycle"] = Recipe("cycle", 7001, _each([{"n": 6 + i} for i in range(10)]))
    r["hard-prism"] = Recipe("prism", 7002, _each([{"k": 3 + i} for i in range(10)]))
    r["hard-ladder"] = Recipe("ladder", 7003, _each([{"k": 3 + i} for i in range(10)]))
    r["hard-grid"] = Recipe(
        "grid", 7004,
        _each([{"rows": a, "cols": b} for a, b in [(2, 3), (2, 4), (2, 5), (3, 3), (3, 4), (3, 5), (2, 6), (4, 4), (3, 6), (4, 5)]]),
    )
    r["hard-deg24"] = Recipe("deg24", 7005, _each([{"k": 3 + i // 2, "subdivide": 2 + i} for i in range(10)]))
    r["hard-tree"] = Recipe("tree", 7006, _each([{"n": 6 + i} for i in range(10)]))
    r["hard-regular"] = Recipe("regular", 7007, _each([{"n": 6 + 2 * (i // 2), "d": 3} for i in range(10)]))
    tiny = [
        ("cycle", {"n": 3}), ("cycle", {"n": 5}), ("prism", {"k": 3}), ("grid", {"rows": 2, "cols": 3}),
        ("tree", {"n": 6}), ("delaunay", {"n": 6, "ratio": 1.4}), ("delaunay", {"n": 8, "ratio": 1.5}),
        ("deg24", {"k": 3, "subdivide": 2}),
    ]
    r["ci-tiny"] = Recipe("mixed", 7100, _each([{"family": f, **p} for f, p in tiny]))
    return r


RECIPES: dict[str, Recipe] = _builtin_recipes()


def build_suite(name: str, recipe: Recipe | None = None) -> list[World]:
    recipe = recipe or RECIPES[name]
    if recipe.family == "mixed":
        out = []
        for i, p in enumerate(recipe.params):
            d = dict(p)
            fam = d.pop("family")
            out.append(generate(fam, [recipe.seed, i], name=f"{name}/{i}", **d))
        return out
    return recipe.build(name)


def suite_hash(specs: list[WorldSpec]) -> str:
    h = hashlib.sha256()
    for s in specs:
        h.update(s.canonical_json().encode())
        h.update(b"\n")
    return h.hexdigest()


@dataclass(frozen=True)
class Suite:
    """A loaded suite: its worlds plus the identity a result must record."""

    name: str
    version: str
    sha256: str
    worlds: tuple[World, ...] = field(repr=False)
    source: str = "topobench"
    #: ``minimal_vertices`` and ``not_unique`` of the manifest (see the module docstring); None: not stored
    minimal_vertices: dict[str, dict[str, int]] | None = field(default=None, repr=False)
    not_unique: dict[str, list[int]] | None = field(default=None, repr=False)
    #: the manifest's ``genus`` (index -> genus, for the non-planar worlds only); None: not stored
    genus: dict[str, int] | None = field(default=None, repr=False)

    @property
    def planar(self) -> tuple[bool, ...]:
        """Per world: whether its rotation system is planar (genus 0), stored or computed."""
        if self.genus is None:
            return tuple(world_genus(w) == 0 for w in self.worlds)
        return tuple(str(i) not in self.genus for i in range(len(self.worlds)))

    def __len__(self) -> int:
        return len(self.worlds)

    def __getitem__(self, i: int) -> World:
        if not 0 <= i < len(self.worlds):
            raise WorldError(f"suite {self.name!r} has worlds 0..{len(self.worlds) - 1}, not {i}")
        return self.worlds[i]

    def identifiability(self) -> list[dict[str, Any]]:
        """Per world: ``identifiable`` and ``minimal_vertices`` per hypothesis class,
        from the manifest when stored (else computed)."""
        from ..identify import CLASSES, world_facts

        if self.minimal_vertices is None or self.not_unique is None:
            return [{c: world_facts(w)[c] for c in CLASSES} for w in self.worlds]
        out = []
        for i, w in enumerate(self.worlds):
            row = {}
            for c in CLASSES:
                m = self.minimal_vertices[c].get(str(i), w.n)
                ident = (c == "multigraph" or not w.multigraph) and m == w.n
                row[c] = {"identifiable": ident, "minimal_vertices": m,
                          "unique": ident and i not in self.not_unique[c]}
            out.append(row)
        return out


def _manifest() -> dict[str, Any]:
    return json.loads(resources.files(__package__).joinpath("data/manifest.json").read_text())


@lru_cache(maxsize=None)
def load_builtin_suite(name: str) -> Suite:
    """Load a shipped suite, checking its content against the manifest hash."""
    man = _manifest()["suites"]
    if name not in man:
        raise WorldError(f"unknown suite {name!r}; shipped: {', '.join(sorted(man))}")
    entry = man[name]
    raw = json.loads(resources.files(__package__).joinpath(f"data/{name}.json").read_text())
    specs = [WorldSpec.model_validate(w) for w in raw["worlds"]]
    digest = suite_hash(specs)
    if digest != entry["sha256"]:
        raise WorldError(f"suite {name!r}: content hash {digest[:12]} does not match the manifest's {entry['sha256'][:12]}")
    return Suite(name, entry["version"], digest, tuple(World.from_spec(s) for s in specs),
                 minimal_vertices=entry.get("minimal_vertices"), not_unique=entry.get("not_unique"),
                 genus=entry.get("genus"))


def builtin_suite_names() -> list[str]:
    return sorted(_manifest()["suites"])


def identifiability_entries(worlds: list[World]) -> dict[str, Any]:
    """The manifest's sparse ``minimal_vertices`` (per hypothesis class, index ->
    smallest equivalent map's size, where it is not the world's own) and
    ``not_unique`` (per class, the identifiable worlds that are not unique)."""
    from ..identify import CLASSES, world_facts

    facts = [world_facts(w) for w in worlds]
    undecided = [w.name for w, f in zip(worlds, facts, strict=True) if any(f[c]["unique"] is None for c in CLASSES)]
    if undecided:
        raise WorldError(f"uniqueness undecided within the search budget for {', '.join(undecided)}")
    return {
        "minimal_vertices": {c: {str(i): f[c]["minimal_vertices"] for i, (w, f) in enumerate(zip(worlds, facts,
                                 strict=True)) if f[c]["minimal_vertices"] != w.n} for c in CLASSES},
        "not_unique": {c: [i for i, f in enumerate(facts) if f[c]["identifiable"] and not f[c]["unique"]]
                       for c in CLASSES},
    }


def genus_entries(worlds: list[World]) -> dict[str, int]:
    """The manifest's sparse ``genus``: index -> genus of every non-planar world."""
    return {str(i): g for i, g in enumerate(world_genus(w) for w in worlds) if g}


def planarity(source: Any) -> tuple[bool, ...]:
    """Per world of any suite (a :class:`Suite`, or a plugin's world source without a
    manifest): whether its rotation system is planar."""
    if isinstance(source, Suite):
        return source.planar
    return tuple(world_genus(source[i]) == 0 for i in range(len(source)))


def write_suites(out: Path = DATA) -> dict[str, Any]:
    """Rebuild every suite from its recipe and write the data files and manifest."""
    out.mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {"version": SUITE_VERSION, "suites": {}}
    for name in sorted(RECIPES):
        specs = [w.to_spec() for w in build_suite(name)]
        (out / f"{name}.json").write_text(
            json.dumps({"name": name, "version": SUITE_VERSION, "recipe": RECIPES[name].to_json(),
                        "worlds": [s.model_dump(mode="json") for s in specs]}, separators=(",", ":")) + "\n"
        )
        manifest["suites"][name] = {
            "version": SUITE_VERSION,
            "worlds": len(specs),
            "sha256": suite_hash(specs),
            "recipe": RECIPES[name].to_json(),
            **identifiability_entries([World.from_spec(s) for s in specs]),
            "genus": genus_entries([World.from_spec(s) for s in specs]),
        }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest
