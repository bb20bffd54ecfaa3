"""The development and the frozen test split of the randomized scene family, and their rendering.

DEV_SEEDS and DEV2_SEEDS are the scenes to develop and tune on. TEST_SEEDS are run only to report, never to
tune: no threshold, constant or choice of method is picked by looking at their figures (not even
"just this once"); their figures are the headline ones. Both are fixed forever. A change of the
family (opal/synth/randomized.py, FAMILY_VERSION) or of the renderer makes new scenes of the same
seeds: figures before and after such a change are not comparable, and the change is said with them.

usage: .venv/bin/python benchmarks/splits.py render --out ~/.cache/opal/splits [--split dev|dev2|test|all] [--jobs 2]
       .venv/bin/python benchmarks/splits.py sheet --out ~/.cache/opal/splits --split test [--frame 0|last]
       .venv/bin/python benchmarks/splits.py rekey --out ~/.cache/opal/splits --split test --seed 5001
       .venv/bin/python benchmarks/splits.py list

Layout: OUT/dev/seed-1000/, OUT/test/seed-5000/, ... each an opal clip of `opal synth randomized
--seed N`, holding render.json (the seed, the family version and a hash of the rendering code, its
syntax without comments and docstrings, and of the config it was rendered with). A clip whose
render.json matches is skipped; any other is rendered again.

example: .venv/bin/python benchmarks/splits.py render --out ~/.cache/opal/splits --jobs 2
         .venv/bin/python benchmarks/generalization.py --splits ~/.cache/opal/splits --split both
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict
from pathlib import Path

DEV_SEEDS = tuple(range(1000, 1024))  # 24 scenes: develop and tune here
# 24 more scenes to develop on (added 2026-12-18): the first 24 are an easy draw, with one unsafe frame
# where the test split has 19; tune on both, and say which
DEV2_SEEDS = tuple(range(2000, 2024))
TEST_SEEDS = tuple(range(5000, 5048))  # 48 scenes: report only, never tune
SPLITS = {"dev": DEV_SEEDS, "dev2": DEV2_SEEDS, "test": TEST_SEEDS}
ROOT = Path(__file__).resolve().parents[1]
# what a rendered clip depends on: the generator and the modules it takes its geometry and truth from
RENDER_SOURCES = (
    "opal/synth",
    "opal/clip",
    "opal/calibration.py",
    "vocab",
    "mapping/zones.py",
    "mapping/config.py",
)


def code_of(source: str) -> str:
    """A module's syntax tree without its docstrings: comments, docstrings and layout do not count."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def render_code_hash() -> str:
    """A hash of the rendering code and of the default config's camera, synth and zones sections."""
    from opal.app.config import load_config

    digest = hashlib.sha256()
    for source in RENDER_SOURCES:
        path = ROOT / source
        for file in sorted(path.rglob("*.py")) if path.is_dir() else [path]:
            digest.update(str(file.relative_to(ROOT)).encode())
            digest.update(code_of(file.read_text(encoding="utf-8")).encode())
    config = load_config()
    settings = {
        "camera": asdict(config.camera),
        "synth": asdict(config.synth),
        "zones": asdict(config.zones),
        "obstacle_height_m": config.classify.obstacle_height_m,
    }
    digest.update(json.dumps(settings, sort_keys=True).encode())
    return digest.hexdigest()[:16]


def render_key(seed: int, code: str) -> dict:
    """What a clip of ``seed`` is rendered from: the seed, the family's version, ``render_code_hash()``."""
    from opal.synth.randomized import FAMILY_VERSION

    return {"scenario": "randomized", "seed": seed, "family_version": FAMILY_VERSION, "code": code}


def clip_path(out: Path, split: str, seed: int) -> Path:
    """Where a split's clip of ``seed`` lives."""
    return out / split / f"seed-{seed}"


def is_current(path: Path, key: dict) -> bool:
    """Whether the clip at ``path`` was rendered, to the end, from ``key``."""
    stamp = path / "render.json"
    try:
        return json.loads(stamp.read_text(encoding="utf-8")) == key
    except (OSError, ValueError):
        return False


def _render(path: str, seed: int, key: dict) -> tuple[str, int, float]:
    """Render one clip (a worker process); render.json last, so a killed render is redone."""
    from opal.app.config import load_config
    from opal.synth.generate import SynthSettings, synthesize_clip

    start = time.perf_counter()
    out = Path(path)
    if out.exists():
        shutil.rmtree(out)
    config = load_config()
    summary = synthesize_clip(
        "randomized",
        out,
        SynthSettings(seed=seed),
        camera=config.camera,
        synth=config.synth,
        zones=config.zones,
        obstacle_height_m=config.classify.obstacle_height_m,
    )
    (out / "render.json").write_text(json.dumps(key) + "\n", encoding="utf-8")
    return path, summary.frames, time.perf_counter() - start


def render(out: Path, splits: list[str], jobs: int) -> int:
    """Render the clips of ``splits`` that are missing or stale; print what was done."""
    from tqdm import tqdm

    todo, current = [], 0
    code = render_code_hash()
    for split in splits:
        for seed in SPLITS[split]:
            key = render_key(seed, code)
            path = clip_path(out, split, seed)
            if is_current(path, key):
                current += 1
            else:
                todo.append((str(path), seed, key))
    print(f"splits {', '.join(splits)}: {current} clips current, {len(todo)} to render -> {out}", flush=True)
    if not todo:
        return 0
    frames, seconds = 0, []
    with ProcessPoolExecutor(max_workers=jobs) as pool, tqdm(total=len(todo), unit="clip", desc="render") as bar:
        futures = [pool.submit(_render, *job) for job in todo]
        for future in as_completed(futures):
            path, count, elapsed = future.result()
            frames += count
            seconds.append(elapsed)
            bar.set_postfix_str(f"{Path(path).name} {count} frames {elapsed:.0f} s")
            bar.update()
    print(
        f"rendered {len(todo)} clips, {frames} frames; {sum(seconds) / len(seconds):.0f} s a clip, "
        f"{sum(seconds) / frames:.2f} s a frame (per worker, {jobs} workers)"
    )
    return 0


def _same_files(a: Path, b: Path) -> list[str]:
    """The files (render.json aside) that differ between two clip folders, or exist in one only."""
    names = {p.relative_to(a) for p in a.rglob("*") if p.is_file()} | {
        p.relative_to(b) for p in b.rglob("*") if p.is_file()
    }
    names.discard(Path("render.json"))
    return sorted(
        str(n)
        for n in names
        if not ((a / n).is_file() and (b / n).is_file() and (a / n).read_bytes() == (b / n).read_bytes())
    )


def rekey(out: Path, split: str, seed: int) -> int:
    """Adopt clips rendered by an older code hash when the current code renders them byte for byte.

    A refactor of the rendering code (a module moved, an import renamed) changes the hash but not
    the images. ``seed``'s clip is rendered again into a temporary folder and compared file by
    file with the stored one; only when all are identical are the render.json of every clip of
    the same family version and config rewritten to the current hash. Any difference: nothing
    is changed and the differing files are printed (render them again).
    """
    import tempfile

    code = render_code_hash()
    stored = clip_path(out, split, seed)
    try:
        old = json.loads((stored / "render.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        print(f"splits.py rekey: {stored}: no finished clip to compare ({exc})", file=sys.stderr)
        return 2
    if old == render_key(seed, code):
        print(f"{stored} is current already (code {code})")
        return 0
    with tempfile.TemporaryDirectory(prefix="opal-rekey-") as tmp:
        fresh = Path(tmp) / "clip"
        _render(str(fresh), seed, render_key(seed, code))
        differ = _same_files(stored, fresh)
    if differ:
        print(f"the current code renders seed {seed} differently: {', '.join(differ[:10])}; render again")
        return 1
    adopted = 0
    for name, seeds in SPLITS.items():
        for other in seeds:
            path = clip_path(out, name, other)
            try:
                key = json.loads((path / "render.json").read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if key == {**render_key(other, code), "code": old["code"]}:
                (path / "render.json").write_text(json.dumps(render_key(other, code)) + "\n", encoding="utf-8")
                adopted += 1
    print(f"seed {seed} rendered byte for byte alike: {adopted} clips of code {old['code']} adopted as {code}")
    return 0


def contact_sheet(out: Path, split: str, which: str) -> Path:
    """A contact sheet of one frame (the first or the last) of every clip of a split, truth drawn."""
    import cv2

    from opal.clip import open_clip
    from opal.synth.preview import Tile, draw_truth, make_contact_sheet, truth_heights

    tiles = []
    for seed in SPLITS[split]:
        with open_clip(clip_path(out, split, seed)) as clip:
            truth = clip.read_truth()
            index = 0 if which == "0" else len(clip) - 1
            scene = truth.extra["factors"]["scene"]
            image = draw_truth(
                clip.read_pair(index).left, truth.frames[index], truth_heights(truth), obstacle_height_m=0.03
            )
        title = (
            f"{seed} #{index} sun {scene['sun_elevation_deg']:.0f} {scene['lighting']} {scene['sky']} "
            f"ev {scene['exposure_stops']:+.1f} q{scene['jpeg_quality']}"
        )
        tiles.append(Tile(title, image))
    path = out / f"{split}-frame-{which}.png"
    cv2.imwrite(
        str(path),
        make_contact_sheet(
            tiles, columns=8, tile_width_px=240, title=f"{split} split, frame {which} of each clip (truth boxes)"
        ),
    )
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    sub = parser.add_subparsers(dest="command", required=True)
    draw = sub.add_parser("render", help="render the splits' clips (skips the current ones)")
    draw.add_argument("--out", type=Path, required=True, help="folder of the splits, e.g. ~/.cache/opal/splits")
    draw.add_argument("--split", choices=[*SPLITS, "all"], default="all")
    draw.add_argument("--jobs", type=int, default=2, help="clips rendered at once (default 2)")
    sheet = sub.add_parser("sheet", help="a contact sheet of the first or last frame of each clip of a split")
    sheet.add_argument("--out", type=Path, required=True, help="folder of the rendered splits")
    sheet.add_argument("--split", choices=list(SPLITS), default="test")
    sheet.add_argument("--frame", choices=["0", "last"], default="0")
    again = sub.add_parser(
        "rekey", help="adopt clips of an older code hash if the current code renders one of them byte for byte"
    )
    again.add_argument("--out", type=Path, required=True, help="folder of the rendered splits")
    again.add_argument("--split", choices=list(SPLITS), default="test")
    again.add_argument("--seed", type=int, required=True, help="the clip rendered again and compared")
    sub.add_parser("list", help="print the seeds of each split")
    args = parser.parse_args(argv)
    if args.command == "list":
        for split, seeds in SPLITS.items():
            print(f"{split}: {len(seeds)} seeds, {seeds[0]}-{seeds[-1]}")
        return 0
    if args.command == "rekey":
        return rekey(args.out.expanduser(), args.split, args.seed)
    if args.command == "sheet":
        print(f"contact sheet: {contact_sheet(args.out.expanduser(), args.split, args.frame)}")
        return 0
    if args.jobs < 1:
        print(f"splits.py: --jobs must be >= 1, got {args.jobs}", file=sys.stderr)
        return 2
    return render(args.out.expanduser(), list(SPLITS) if args.split == "all" else [args.split], args.jobs)


if __name__ == "__main__":
    sys.exit(main())
