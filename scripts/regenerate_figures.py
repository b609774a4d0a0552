"""Redraw the committed figures from the current code and record each in
docs/figures/manifest.json, which tests/test_figures_manifest.py checks.

    python3 scripts/regenerate_figures.py                 # every figure (full mode, minutes)
    python3 scripts/regenerate_figures.py --only fig4 fig10 vdp_isochrons

For each PNG the manifest records the hash of the code that drew it (the gallery function, the
gallery helpers it calls and the jaxphase modules it names: `jaxphase._gallery.figure_code_hash`),
the hash of the numbers it shows (its entry in docs/figures/gallery/figures.json, or the main
job's summary.json) and the hash of the PNG itself. Only figures drawn by this run get an entry:
a failed figure keeps no entry, so the test reports it.

Run it from the repository root (so that `import jaxphase` is this checkout's).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

FIGDIR = os.path.join(ROOT, "docs", "figures")
GALLERY = os.path.join(FIGDIR, "gallery")
MANIFEST = os.path.join(FIGDIR, "manifest.json")
#: The README's figure: the main job's isochron map (the README's own command).
MAIN_JOB = [
    "isochrons",
    "--model",
    "van-der-pol",
    "--grid",
    "200",
    "--xlim",
    "-3",
    "3",
    "--ylim",
    "-3",
    "3",
]


def _sha(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _load_manifest() -> dict:
    try:
        with open(MANIFEST) as f:
            return json.load(f)
    except (OSError, ValueError):
        return {"figures": {}}


def _entry(name: str, png: str, numbers_sha: str) -> dict:
    import jax

    from jaxphase._gallery import figure_code_hash

    code, parts = figure_code_hash(name)
    return {
        "drawn_by": name,
        "code_sha256": code,
        "code_parts": parts,
        "numbers_sha256": numbers_sha,
        "png_sha256": _sha(png),
        "drawn_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "jax": jax.__version__,
    }


def main(argv=None) -> int:
    from jaxphase._gallery import (
        FIGURES,
        OTHER_FIGURE_CODE,
        figure_owner,
        make_gallery,
        numbers_hash,
    )

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", help="figure names (default: all)")
    args = p.parse_args(argv)
    names = args.only or [*FIGURES, *OTHER_FIGURE_CODE]
    bad = [n for n in names if n not in FIGURES and n not in OTHER_FIGURE_CODE]
    if bad:
        p.error(f"unknown figure(s) {', '.join(bad)}")
    manifest = _load_manifest()
    figs = manifest.setdefault("figures", {})
    failed = []

    gallery = [n for n in names if n in FIGURES]
    if gallery:
        index = make_gallery(GALLERY, only=gallery)
        for name in gallery:
            entry = index["figures"][name]
            stale = [k for k, v in figs.items() if v.get("drawn_by") == name]
            for k in stale:
                del figs[k]
            if entry["status"] != "ok":
                failed.append(name)
                continue
            nsha = numbers_hash(entry["numbers"])
            for fn in sorted(os.listdir(GALLERY)):
                stem, ext = os.path.splitext(fn)
                if ext == ".png" and figure_owner(stem) == name:
                    figs[f"gallery/{fn}"] = _entry(name, os.path.join(GALLERY, fn), nsha)

    if "vdp_isochrons" in names:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "jaxphase", *MAIN_JOB, "--out", tmp]
            r = subprocess.run(cmd, cwd=ROOT)
            if r.returncode != 0:
                failed.append("vdp_isochrons")
                figs.pop("vdp_isochrons.png", None)
            else:
                dst = os.path.join(FIGDIR, "vdp_isochrons.png")
                shutil.copyfile(os.path.join(tmp, "isochrons.png"), dst)
                with open(os.path.join(tmp, "summary.json")) as f:
                    summary = json.load(f)
                # The summary's timings change from run to run: hash what the figure shows.
                summary = {
                    k: v for k, v in summary.items() if "time" not in k and "second" not in k
                }
                figs["vdp_isochrons.png"] = _entry("vdp_isochrons", dst, numbers_hash(summary))

    manifest["figures"] = dict(sorted(figs.items()))
    manifest["note"] = (
        "Written by scripts/regenerate_figures.py; checked by tests/test_figures_manifest.py."
    )
    with open(MANIFEST, "w") as f:
        json.dump(manifest, f, indent=1)
        f.write("\n")
    if failed:
        print(f"failed: {', '.join(failed)} (no manifest entry)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
