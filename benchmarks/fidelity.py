"""Fidelity on real faces, against MediaPipe's blendshape scores, and on synthetic footage
against the exact truth, both through the defaults.

    .venv/bin/python benchmarks/fidelity.py [CLIP ...] [--out out/fidelity] [--seeds 3 5 6] [--no-synthetic]

The peer is MediaPipe's FaceLandmarker with its blendshape head (the same .task bundle
physrig's models come from), run in the separate environment benchmarks/track.py builds;
it is a reference here, never part of physrig.

For every clip (default: every MP4 of ../shared/footage), ``physrig animate CLIP --layout
render --csv-fps source`` as a user runs it, then MediaPipe on the input and on physrig's
render. Over the channels the performer works (MediaPipe's score on the input has a
standard deviation above 0.05):
- agreement: Pearson r between physrig's weight and MediaPipe's score of the input;
- cycle: MediaPipe's score of the render against its score of the input (r, and the mean
  absolute difference; that also with each side measured from its median over the neutral
  frames physrig calibrated on, which leaves out the performer's resting face);
- L-R gap: |r_Left - r_Right| of the agreement for each Left/Right pair with a side worked;
- beside the cycle, the same figures for two readings with no render in them
  (benchmarks/_cycle_bounds.py): physrig's weights through the embedding's model of the
  tracker, and the performer's own landmark motion moved onto the default head;
- a contact sheet (input | render at 8 moments) in --out.
Medians over channels, per clip. Then the rendered neutral default head as MediaPipe reads
it (eyeBlink and eyeSquint should be near 0), with a one-sided blink that checks the two
tools name the sides alike. Then the synthetic chain (``physrig synth``, ``track``,
``solve``, no focal length and no neutral start given) per seed: the weights' MAE over
the shapes the performance exercises (truth above 0.1 in some frame), each such shape's
MAE and r, and the head rotation's error (median, p90, max); beside it, what bounds it
(benchmarks/_pose_anchors.py): the pose fitted with the true weights and focal length,
MediaPipe's own head pose on the same videos, and how much of each badly recovered
shape's landmark motion the tracker follows.
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FOOTAGE = REPO.parent / "shared" / "footage"
WORKER = REPO / "benchmarks" / "_mediapipe_worker.py"
sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO))

from chain import rotation_error_deg  # noqa: E402
from track import mediapipe_python, task_bundle  # noqa: E402

ACTIVE_STD = 0.05


def physrig(*args) -> None:
    done = subprocess.run([sys.executable, "-m", "pipeline", *map(str, args)], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"physrig {' '.join(map(str, args))} failed: {done.stderr.strip()}")


def mediapipe_scores(py: Path, task: Path, source: Path) -> dict[str, np.ndarray]:
    """MediaPipe's blendshape scores of a video (VIDEO mode) or of stills (.npy, IMAGE mode):
    name -> (T,) array, NaN where it found no face."""
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "s.npz"
        subprocess.run([str(py), str(WORKER), str(task), str(source), str(out),
                        "blendshapes"], check=True, capture_output=True)
        z = np.load(out)
        return {str(n): z["scores"][:, i] for i, n in enumerate(z["names"]) if n != "_neutral"}


def read_csv_weights(path: Path) -> dict[str, np.ndarray]:
    """The 52 weights of a Live Link Face CSV, by ARKit name (camelCase)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array([[float(v) for v in r[2:]] for r in rows[1:]])
    return {h[0].lower() + h[1:]: body[:, i] for i, h in enumerate(header[2:]) if i < 52}


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or a[ok].std() < 1e-9 or b[ok].std() < 1e-9:
        return 0.0
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def pair(name: str) -> str | None:
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if name.endswith(a):
            return name[: -len(a)] + b
    return None


def contact_sheet(clip: Path, render: Path, out: Path, moments: int = 8) -> None:
    """Input | render at ``moments`` evenly spaced frames, two pairs a row."""
    import av
    from PIL import Image

    def frames(path):
        with av.open(str(path)) as c:
            return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]

    a, b = frames(clip), frames(render)
    n = min(len(a), len(b))
    tiles = []
    for k in np.linspace(0, n - 1, moments).round().astype(int):
        h = 256
        left = Image.fromarray(a[k]).resize((round(a[k].shape[1] * h / a[k].shape[0]), h))
        right = Image.fromarray(b[k]).resize((round(b[k].shape[1] * h / b[k].shape[0]), h))
        tile = Image.new("RGB", (left.width + right.width, h))
        tile.paste(left, (0, 0))
        tile.paste(right, (left.width, 0))
        tiles.append(tile)
    w = max(t.width for t in tiles)
    sheet = Image.new("RGB", (2 * w, 256 * ((len(tiles) + 1) // 2)), (255, 255, 255))
    for i, t in enumerate(tiles):
        sheet.paste(t, ((i % 2) * w, (i // 2) * 256))
    sheet.save(out)


def cycle_figures(seen: dict, other: dict, active: list[str], rest: np.ndarray, n: int) -> tuple[dict, dict, dict]:
    """Per active channel: Pearson r, the mean absolute difference, and that with each side
    measured from its median over the ``rest`` frames, of ``other``'s scores against ``seen``'s."""
    r = {k: pearson(other[k][:n], seen[k][:n]) for k in active}
    mae = {k: float(np.nanmean(np.abs(other[k][:n] - seen[k][:n]))) for k in active}
    if not len(rest):
        return r, mae, dict(mae)
    rest_mae = {k: float(np.nanmean(np.abs((other[k][:n] - np.nanmedian(other[k][rest]))
                                           - (seen[k][:n] - np.nanmedian(seen[k][rest]))))) for k in active}
    return r, mae, rest_mae


def real_clip(py, task, clip: Path, work: Path, prior: list[str], head) -> dict:
    from tracking import load_track

    render = work / f"{clip.stem}.mp4"
    weights_csv = work / f"{clip.stem}.csv"
    physrig("animate", clip, "--layout", "render", "-o", render, "--csv", weights_csv, "--csv-fps", "source",
            "--no-cache", *prior)
    report = json.loads(render.with_suffix(".report.json").read_text())
    ours = read_csv_weights(weights_csv)
    seen = mediapipe_scores(py, task, clip)
    cycle = mediapipe_scores(py, task, render)
    n = min(len(next(iter(seen.values()))), len(next(iter(ours.values()))), len(next(iter(cycle.values()))))
    active = [k for k, v in seen.items() if np.nanstd(v[:n]) > ACTIVE_STD and k in ours]
    agree = {k: pearson(ours[k][:n], seen[k][:n]) for k in seen if k in ours}
    # Each side is also measured from its own reading of the performer's neutral frames
    # (those physrig calibrated on): what is left when the performer's resting face (brows
    # that read raised at rest) is not asked of the character.
    rest = np.array([f for f in report["fit"].get("calibration_frames", []) if f < n], dtype=int)
    cyc, mae, rest_mae = cycle_figures(seen, cycle, active, rest, n)
    # The same two readings with no render in them (benchmarks/_cycle_bounds.py).
    track = work / f"{clip.stem}.track.npz"
    physrig("track", clip, "-o", track)
    weights = np.stack([ours[k][:n] for k in head.rig.names], axis=1)
    bounds = {"through the embedding's model": cycle_figures(seen, head.through_model(weights), active, rest, n),
              "the performer's own landmark motion on the head": cycle_figures(
                  seen, head.performer_motion(load_track(track).landmarks[:n], rest if len(rest) else np.arange(n)),
                  active, rest, n)}
    gaps = {}
    for k in active:
        other = pair(k)
        if other in agree and (k.endswith("Left") or other not in active):
            gaps[k.replace("Left", "").replace("Right", "")] = abs(agree[k] - agree[other])
    contact_sheet(clip, render, work / f"{clip.stem}_sheet.png")
    return {"clip": clip.stem, "active": active, "agree": {k: agree[k] for k in active}, "cycle": cyc, "mae": mae,
            "gaps": gaps, "rtf": report["realtime_factor"], "frames": n, "rest_mae": rest_mae, "bounds": bounds}


def print_clip(r: dict) -> None:
    med = lambda d: float(np.median(list(d.values()))) if d else float("nan")  # noqa: E731
    print(f"{r['clip']:12s} {r['frames']:5d} frames, {len(r['active']):2d} active: agreement r {med(r['agree']):.2f}, "
          f"cycle r {med(r['cycle']):.2f}, cycle MAE {np.mean(list(r['mae'].values())):.3f} "
          f"(from each side's rest {np.mean(list(r['rest_mae'].values())):.3f}), L-R gap {med(r['gaps']):.2f}; animate RTF {r['rtf']:.2f}", flush=True)
    print("    " + ", ".join(f"{k} {r['agree'][k]:.2f}/{r['cycle'][k]:.2f}/{r['mae'][k]:.2f}" for k in r["active"]))
    print("    without a render, the cycle " + "; ".join(
        f"{name}: r {med(c):.2f}, MAE {np.mean(list(m.values())):.3f} (from rest {np.mean(list(q.values())):.3f})"
        for name, (c, m, q) in r["bounds"].items()))


def neutral_check(py, task, work: Path) -> None:
    """MediaPipe on the default head rendered as ``physrig animate`` renders it: neutral,
    and with the rig's eyeBlinkLeft alone (which side MediaPipe names)."""
    from pipeline._look import render_options
    from pipeline._embed import default_embedded_rig
    from render import FaceRenderer
    from rig import face_paint

    rig = default_embedded_rig()
    stills = []
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), render_options(640, 480),
                      depth=False, paint=face_paint(rig)) as fr:
        for shape in (None, "eyeBlinkLeft", "mouthSmileLeft"):
            V = rig.neutral if shape is None else rig.neutral + rig.deltas[rig.names.index(shape)]
            stills.append(fr.render(V).color)
    np.save(work / "stills.npy", np.stack(stills))
    s = mediapipe_scores(py, task, work / "stills.npy")
    print("rendered neutral default head: " + ", ".join(
        f"{k} {s[k][0]:.3f}" for k in ("eyeBlinkLeft", "eyeBlinkRight", "eyeSquintLeft", "eyeSquintRight",
                                       "eyeWideLeft", "eyeWideRight", "jawOpen", "mouthClose")))
    for i, shape in ((1, "eyeBlinkLeft"), (2, "mouthSmileLeft")):
        other = pair(shape)
        print(f"the rig's {shape} alone: MediaPipe {shape} {s[shape][i]:.2f}, {other} {s[other][i]:.2f}")


def synthetic(seeds: list[int], seconds: float, work: Path, prior: list[str], py: Path, task: Path) -> None:
    from _pose_anchors import mediapipe_rotations, rotations_with_true_weights, tracked_share, view_model_errors
    from pipeline._embed import default_embedded_rig
    from rig import load_performance
    from tracking import load_track

    rig = default_embedded_rig()
    errors, rots, floor, peer = [], [], [], []
    for seed in seeds:
        d = work / f"synth{seed}"
        physrig("synth", "-o", d, "--seconds", seconds, "--random-state", seed)
        physrig("track", d / "video.mp4", "-o", d / "track.npz")
        physrig("solve", d / "track.npz", "-o", d / "performance.npz", *prior)
        perf = load_performance(d / "performance.npz")
        truth = np.load(d / "truth.npz")
        names = [str(n) for n in truth["names"]]
        W = perf.weights[:, [perf.names.index(n) for n in names]]
        T = truth["weights"]
        ex = T.max(axis=0) > 0.1
        r = [rotation_error_deg(perf.pose[k, :3, :3], truth["pose_camera"][k, :3, :3]) for k in range(len(T))]
        e = np.abs(W - T)
        print(f"seed {seed}: MAE {e[:, ex].mean():.4f} over {int(ex.sum())} exercised shapes "
              f"(all 52: {e.mean():.4f}); rotation median {np.median(r):.2f} p90 {np.percentile(r, 90):.2f} "
              f"max {max(r):.2f} deg", flush=True)
        errors.append((W, T, ex))
        rots += r
        floor += list(rotations_with_true_weights(rig, load_track(d / "track.npz").landmarks, truth))
        peer += list(mediapipe_rotations(py, task, d / "video.mp4", WORKER, truth))
    spread = lambda r: f"median {np.median(r):.2f} p90 {np.percentile(r, 90):.2f} max {max(r):.2f} deg"  # noqa: E731
    print(f"all seeds: rotation {spread(rots)}")
    print("  the pose fitted with the true weights and focal length (what the tracked landmarks allow): "
          + spread(floor))
    print(f"  MediaPipe's own head pose, its best constant offset removed: {spread(peer)}; physrig's median is "
          f"{np.median(rots) / np.median(peer):.2f} of MediaPipe's")
    print("  the neutral's landmarks as the embedding models them, against the tracker (RMS px; surface points "
          "alone): " + ", ".join(f"{k} {m:.2f} ({s:.2f})" for k, (m, s) in view_model_errors(rig).items()))
    rows = []
    for i, n in enumerate(names):
        used = [(W[:, i], T[:, i]) for W, T, ex in errors if ex[i]]
        if used:
            w, t = np.concatenate([u[0] for u in used]), np.concatenate([u[1] for u in used])
            rows.append((n, float(np.abs(w - t).mean()), pearson(w, t)))
    print(f"exercised shapes ({len(rows)}), MAE over them {np.mean([m for _, m, _ in rows]):.4f}, worst "
          f"{max(m for _, m, _ in rows):.3f}: " + ", ".join(f"{n} {m:.3f} (r {c:.2f})"
                                                             for n, m, c in sorted(rows, key=lambda x: -x[1])))
    share = tracked_share(rig)
    print("  of the landmarks' motion under each shape above 0.06, the tracker follows: " + ", ".join(
        f"{n} {100 * share[rig.names.index(n)]:.0f}%" for n, m, _ in sorted(rows, key=lambda x: -x[1]) if m > 0.06))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("clips", nargs="*", type=Path, help="videos (default: every MP4 of ../shared/footage)")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "fidelity", help="contact sheets and renders")
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 5, 6])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--no-synthetic", action="store_true", help="only the real clips")
    ap.add_argument("--no-real", action="store_true", help="only the neutral check and the synthetic chain")
    ap.add_argument("--network-prior", default=None, metavar="NU",
                    help="passed to animate and solve (0: the landmarks alone; default: physrig's default)")
    args = ap.parse_args()
    prior = [] if args.network_prior is None else ["--network-prior", args.network_prior]
    args.out.mkdir(parents=True, exist_ok=True)
    py, task = mediapipe_python(), task_bundle()
    t0 = time.perf_counter()
    print("channel figures: agreement r / cycle r / cycle MAE", flush=True)
    if not args.no_real:
        from _cycle_bounds import HeadReader

        results, head = [], HeadReader()
        for clip in args.clips or sorted(FOOTAGE.glob("*.mp4")):
            results.append(real_clip(py, task, clip, args.out, prior, head))
            print_clip(results[-1])
        med = lambda key: np.median([np.median(list(r[key].values())) for r in results])  # noqa: E731
        print(f"median over clips: agreement r {med('agree'):.2f}, cycle r {med('cycle'):.2f}, "
              f"cycle MAE {np.median([np.mean(list(r['mae'].values())) for r in results]):.3f} (from each side's "
              f"rest {np.median([np.mean(list(r['rest_mae'].values())) for r in results]):.3f}), "
              f"L-R gap {med('gaps'):.2f}; contact sheets in {args.out}")
    neutral_check(py, task, args.out)
    if not args.no_synthetic:
        synthetic(args.seeds, args.seconds, args.out, prior, py, task)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
