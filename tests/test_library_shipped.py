"""The library shipped in primitives/: it validates, it belongs to the model in models/ (so changing the
model fails here until the library is re-exported), and its gaits still do in simulation what it records.

These tests fail (they do not skip) when nothing is shipped: `dyret run` needs the default library right
after install. Produce it with the two commands in docs/library-format.md ("The shipped default library").
"""

from __future__ import annotations

import hashlib
import os

from dyretkit.library import format as fmt
from dyretkit.library.loader import DEFAULT_LIBRARY, default_library_dir, load_library, primitives_dir
from dyretkit.library.report import resimulate
from dyretkit.robot import load_meta, model_hash

RECIPE = ("dyret evolve --out runs/default && dyret export runs/default --name dyret-default "
          "--version 1.0.0 --out primitives/")
# The evaluator is deterministic (a genome's result does not depend on batch, chunking or workers), so a
# re-simulation must reproduce the recorded descriptors to within float noise.
TOLERANCE = 1e-9
# A deterministic sample spread over the library (first and last included). Each gait of 3.0.0 is 8 robust
# scenarios of 10 s, so 40 gaits were 320 walks (22 s of a CI worker); a change of model or evaluator moves
# every gait's labels far past TOLERANCE, so 20 (160 walks) fail on it as surely.
# DYRET_RESIM_ALL=1 (or `dyret library validate primitives/dyret-default --resimulate 100000`) does all.
SAMPLE = 20


def shipped_versions():
    root = primitives_dir()
    found = []
    if root.is_dir():
        for lib in sorted(root.iterdir()):
            if lib.is_dir():
                found += [v for v in sorted(lib.iterdir()) if v.is_dir() and fmt.semver_key(v.name)]
    assert found, f"no library shipped in {root}: produce it with `{RECIPE}`"
    return found


def test_the_default_library_is_shipped():
    shipped_versions()
    d = default_library_dir()
    assert d.parent.name == DEFAULT_LIBRARY
    assert load_library(d).primitives


def test_every_shipped_library_validates_and_matches_models():
    meta = load_meta()
    for d in shipped_versions():
        lib = load_library(d)  # refuses a library of another model: the model hash must match models/
        assert lib.model_hash == model_hash(meta)
        for name, digest in lib.manifest["model"]["files"].items():
            assert hashlib.sha256((meta.mjcf.parent / name).read_bytes()).hexdigest() == digest, name
        cmds = lib.manifest["provenance"]["commands"]
        assert cmds[0].startswith("dyret evolve") and cmds[-1].startswith("dyret export"), cmds
        sel = lib.manifest["selection"]
        assert lib.manifest["provenance"]["run"]["complete"] is True
        # every elite of the final archive is accounted for: exported (less the cells earlier elites refilled),
        # excluded for one stated reason, or left out for another gait in its cell of a coarser library grid
        assert sel["exported"] == len(lib.primitives) > 0
        from_final = sel["exported"] - sel.get("fallback_exported", 0) + sel.get("merged_in_cell", 0)
        assert sel["archive_elites"] == (from_final + sel["excluded_fallen"] + sel["excluded_below_min"]
                                         + sel["excluded_outside_limits"] + sel.get("excluded_unreliable", 0)
                                         + sel.get("excluded_overspeed", 0) + sel.get("excluded_uncertified", 0))


def test_shipped_primitives_reproduce_their_recorded_descriptors():
    lib = load_library(default_library_dir())
    n = len(lib.primitives) if os.environ.get("DYRET_RESIM_ALL") else SAMPLE
    r = resimulate(lib, n=n, workers=2)
    assert len(r.ids) == min(n, len(lib.primitives))
    assert not r.fell, f"shipped primitives fall when re-simulated: {r.fell}"
    for q in ("turn_rate", "speed", "fitness"):
        assert r.max_dev[q] <= TOLERANCE, f"{q} differs by {r.max_dev[q]} ({r.worst[q]}): re-export the library"
