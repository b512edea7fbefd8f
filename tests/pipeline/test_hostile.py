"""Hostile input through every command: an output that is an input, streams and devices
for files, damaged and malformed files of every format, values out of range, a cache
that cannot be used, a full or read-only disk. Each case asserts what a user relies on:
the exit status, one line on stderr naming the problem (no traceback, no temporary file
named), no output or partial file left, and every input byte-identical afterwards."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field

import numpy as np
import pytest

from tests.conftest import BUILT, cache_home_with_assets
from tests.pipeline.hostile import (build_assets, copy_of, fifo, folder, glb_edit, npz_edit, pickled,
                                    readonly_bind, run_cli, snapshot, text, tmpfs, assert_one_line)

PREVIEW = ["preview", "--expressions", "up", "--seconds", "0.1", "--size", "64x64"]
JIGGLE = ["jiggle", "--seconds", "0.2", "--size", "64x64"]
CLOBBER = "would destroy the input"


@dataclass
class Case:
    id: str
    argv: list
    match: str
    code: int = 1
    files: dict = field(default_factory=dict)  # name -> maker(assets, path), made in the case's folder
    expect: tuple = ()  # the outputs a case that succeeds (with a warning) writes


def _cases() -> list[Case]:
    c = []
    # 1. An output that is an input (or another output): refused, the input untouched.
    for id_, argv in [
        ("animate-o-is-video", ["animate", "clip.mp4", "-o", "clip.mp4"]),
        ("track-o-is-video", ["track", "clip.mp4", "-o", "clip.mp4"]),
        ("jiggle-o-is-mesh", ["jiggle", "mesh.obj", "-o", "mesh.obj"]),
        ("preview-o-is-rig", PREVIEW + ["--rig", "rig.npz", "-o", "rig.npz"]),
        ("solve-o-is-track", ["solve", "track.npz", "-o", "track.npz"]),
        ("solve-csv-is-track", ["solve", "track.npz", "-o", "out/p.npz", "--csv", "track.npz"]),
        ("solve-o-is-rig", ["solve", "track.npz", "--rig", "rig.npz", "-o", "rig.npz"]),
        ("track-overlay-is-video", ["track", "clip.mp4", "-o", "out/t.npz", "--overlay", "clip.mp4"]),
        ("animate-csv-is-video", ["animate", "clip.mp4", "-o", "out/a.mp4", "--csv", "clip.mp4"]),
        ("animate-glb-is-video", ["animate", "clip.mp4", "-o", "out/a.mp4", "--glb", "clip.mp4"]),
        ("animate-pc2-is-video", ["animate", "clip.mp4", "-o", "out/a.mp4", "--pc2", "clip.mp4"]),
        ("animate-report-is-video", ["animate", "clip.mp4", "-o", "out/a.mp4", "--report", "clip.mp4"]),
        ("animate-glb-is-character", ["animate", "clip.mp4", "--character", "rig.glb", "-o", "out/a.mp4",
                                      "--glb", "rig.glb"]),
        ("animate-csv-is-beta-map", ["animate", "clip.mp4", "--beta", "beta.json", "-o", "out/a.mp4",
                                     "--csv", "beta.json"]),
        ("animate-o-is-video-by-dotdot", ["animate", "clip.mp4", "-o", "out/../clip.mp4"]),
        ("animate-o-is-video-by-absolute", ["animate", "clip.mp4", "-o", "{abs}/clip.mp4"]),
        ("clone-preview-is-target", ["clone", "--target", "mesh.obj", "-o", "out/c.npz", "--preview", "mesh.obj"]),
        ("clone-o-is-target", ["clone", "--target", "rig.glb", "-o", "rig.glb"]),
        ("clone-preview-is-pairs", ["clone", "--target", "mesh.obj", "--correspondences", "pairs.json",
                                    "-o", "out/c.npz", "--preview", "pairs.json"]),
        ("clone-o-is-source-rig", ["clone", "--target", "mesh.obj", "--rig", "rig.npz", "-o", "rig.npz"]),
        ("embed-o-is-rig", ["embed", "--rig", "rig.npz", "-o", "rig.npz"]),
        ("embed-o-is-override", ["embed", "--rig", "rig.npz", "--override", "override.json", "-o", "override.json"]),
        ("synth-o-holds-its-rig", ["synth", "--rig", "sy/truth.npz", "-o", "sy", "--seconds", "0.2"]),
        ("jiggle-o-is-boundary", JIGGLE + ["mesh.obj", "--boundary", "boundary.json", "-o", "boundary.json"]),
    ]:
        files = {"sy/truth.npz": copy_of("rig.npz")} if "synth" in id_ else {}
        c.append(Case(id_, argv, CLOBBER, files=files))
    c += [
        Case("animate-o-is-video-by-symlink", ["animate", "clip.mp4", "-o", "link.mp4"], CLOBBER,
             files={"link.mp4": lambda a, p: os.symlink("clip.mp4", p)}),
        Case("track-o-is-video-by-hard-link", ["track", "clip.mp4", "-o", "hard.npz"], CLOBBER,
             files={"hard.npz": lambda a, p: os.link(p.parent / "clip.mp4", p)}),
        Case("animate-three-outputs-one-path", ["animate", "clip.mp4", "-o", "out/a.mp4", "--glb", "out/a.mp4",
                                                "--csv", "out/a.mp4"], "both name"),
        Case("animate-csv-glb-one-path", ["animate", "clip.mp4", "-o", "out/a.mp4", "--csv", "out/x",
                                          "--glb", "out/x"], "both name"),
        Case("animate-report-is-output", ["animate", "clip.mp4", "-o", "out/a.mp4", "--report", "out/a.mp4"],
             "both name"),
        Case("solve-csv-is-output", ["solve", "track.npz", "-o", "out/p.npz", "--csv", "out/p.npz"], "both name"),
        Case("track-overlay-is-output", ["track", "clip.mp4", "-o", "out/t.npz", "--overlay", "out/t.npz"],
             "both name"),
        Case("batch-input-in-a-take-folder", ["batch", "out/clip/clip.mp4", "-o", "out"], "lies where the batch writes",
             files={"out/clip/clip.mp4": copy_of("clip.mp4")}),
        Case("batch-manifest-list-of-numbers", ["batch", "m.json", "-o", "out/b"], "must be a list of takes",
             files={"m.json": text("[1, 2]")}),
        Case("batch-physics-string", ["batch", "m.json", "-o", "out/b"], "sets frequency to 'high'",
             files={"m.json": text('[{"video": "clip.mp4", "physics": "p.json"}]'),
                    "p.json": text('{"frequency": "high"}')}),
        Case("clone-preview-is-output", ["clone", "--target", "mesh.obj", "-o", "out/c.glb", "--preview", "out/c.glb"],
             "both name"),
    ]
    # 2. Streams, devices and folders where a file is read: refused before reading (never a hang).
    for cmd, flag_argv in [
        ("track", lambda p: ["track", p, "-o", "out/t.npz"]),
        ("animate", lambda p: ["animate", p, "-o", "out/a.mp4"]),
        ("solve", lambda p: ["solve", p, "-o", "out/p.npz"]),
        ("solve-rig", lambda p: ["solve", "track.npz", "--rig", p, "-o", "out/p.npz"]),
        ("preview", lambda p: PREVIEW + ["--rig", p, "-o", "out/p.mp4"]),
        ("jiggle", lambda p: JIGGLE + [p, "-o", "out/j.mp4"]),
        ("jiggle-boundary", lambda p: JIGGLE + ["mesh.obj", "--boundary", p, "-o", "out/j.mp4"]),
        ("clone", lambda p: ["clone", "--target", p, "-o", "out/c.npz"]),
        ("clone-pairs", lambda p: ["clone", "--target", "mesh.obj", "--correspondences", p, "-o", "out/c.npz"]),
        ("embed", lambda p: ["embed", "--rig", p, "-o", "out/e.npz"]),
        ("embed-override", lambda p: ["embed", "--rig", "rig.npz", "--override", p, "-o", "out/e.npz"]),
        ("animate-beta", lambda p: ["animate", "clip.mp4", "--beta", p + ".json", "-o", "out/a.mp4"]),
        ("animate-character", lambda p: ["animate", "clip.mp4", "--character", p, "-o", "out/a.mp4"]),
    ]:
        c.append(Case(f"{cmd}-fifo", flag_argv("pipe"), "is a FIFO", files={"pipe": fifo, "pipe.json": fifo}))
        if cmd not in ("track", "animate"):  # (a folder is an image sequence there)
            c.append(Case(f"{cmd}-folder", flag_argv("dir"), "is a folder",
                          files={"dir": folder, "dir.json": folder}))
        if cmd != "animate-beta":
            c.append(Case(f"{cmd}-dev-zero", flag_argv("/dev/zero"), "is a character device"))
    c += [
        Case("track-empty-folder", ["track", "dir", "-o", "out/t.npz"], "holds no images", files={"dir": folder}),
        Case("track-missing", ["track", "nope.mp4", "-o", "out/t.npz"], "video not found"),
        Case("solve-missing", ["solve", "nope.npz", "-o", "out/p.npz"], "not found"),
        Case("track-text-as-video", ["track", "notes.mp4", "-o", "out/t.npz"], "cannot open .* as a video",
             files={"notes.mp4": text("hello")}),
    ]
    # 3. Malformed GLB structure (read as a rig by preview, as a character by animate).
    glbs = {
        "json-list": (lambda g: [g], "not an object"),
        "string-material": (lambda g: g.__setitem__("materials", ["skin"]), "'materials' is not a list of objects"),
        "meshes-dict": (lambda g: g.__setitem__("meshes", {"a": 1}), "'meshes' is not a list"),
        "accessor-count-1e12": (lambda g: g["accessors"][0].__setitem__("count", 10 ** 12), "accessor 0 needs"),
        "accessor-count-string": (lambda g: g["accessors"][0].__setitem__("count", "4"), "accessor 0 has no valid"),
        "primitives-string": (lambda g: g["meshes"][0].__setitem__("primitives", "x"), "primitives are not"),
        "attributes-list": (lambda g: g["meshes"][0]["primitives"][0].__setitem__("attributes", [0]), "malformed"),
        "position-out-of-range": (lambda g: g["meshes"][0]["primitives"][0]["attributes"].__setitem__("POSITION", 999),
                                  "names an accessor that is not there"),
        "view-past-binary": (lambda g: g["bufferViews"][0].__setitem__("byteLength", 10 ** 9), "runs past"),
        "external-buffer": (lambda g: g["buffers"][0].__setitem__("uri", "/etc/passwd"), "external file"),
        "component-type": (lambda g: g["accessors"][0].__setitem__("componentType", 1), "accessor 0 has no valid"),
        "targets-dict": (lambda g: g["meshes"][0]["primitives"][0].__setitem__("targets", {"a": 0}), "malformed"),
        "material-out-of-range": (lambda g: g["meshes"][0]["primitives"][0].__setitem__("material", 99),
                                  "names material 99"),
        "extras-list": (lambda g: g["meshes"][0].__setitem__("extras", [1]), "extras are not an object"),
        "negative-offset": (lambda g: g["bufferViews"][0].__setitem__("byteOffset", -8), "buffer view 0"),
    }
    for name, (edit, match) in glbs.items():
        c.append(Case(f"glb-{name}", PREVIEW + ["--rig", "bad.glb", "-o", "out/p.mp4"], match,
                      files={"bad.glb": glb_edit(edit)}))
    c += [
        Case("glb-truncated", PREVIEW + ["--rig", "bad.glb", "-o", "out/p.mp4"], "truncated",
             files={"bad.glb": copy_of("rig.glb", 0.6)}),
        Case("glb-not-glb", PREVIEW + ["--rig", "bad.glb", "-o", "out/p.mp4"], "not a GLB",
             files={"bad.glb": text("not a model at all " * 10)}),
        Case("glb-character-json-list", ["animate", "clip.mp4", "--character", "bad.glb", "-o", "out/a.mp4"],
             "not an object", files={"bad.glb": glb_edit(lambda g: [g])}),
    ]
    # 4. Malformed tracks for solve (each a real track with one thing broken).
    def track(edit, match, id_):
        c.append(Case(f"track-{id_}", ["solve", "bad.npz", "-o", "out/p.npz", "--csv", "out/p.csv"], match,
                      files={"bad.npz": npz_edit("track.npz", edit)}))

    track(lambda z: z.update(landmarks=z["landmarks"][:, :, :1], raw_landmarks=z["raw_landmarks"][:, :, :1]),
          "disagree", "one-column-landmarks")
    track(lambda z: z.update(timestamps=z["timestamps"][:5]), "disagree", "short-timestamps")
    track(lambda z: z.update(frame_size=np.array([0, 0])), "frame size", "frame-size-zero")
    track(lambda z: z.update(timestamps=z["timestamps"] * np.nan), "NaN", "nan-timestamps")
    track(lambda z: z.update(timestamps=z["timestamps"][::-1].copy()), "do not increase", "reversed-timestamps")
    track(lambda z: z.update(landmarks=np.zeros_like(z["landmarks"])), "one point", "all-zero-landmarks")
    track(lambda z: z.update(landmarks=np.full_like(z["landmarks"], np.inf)), "infinite", "infinite-landmarks")
    track(lambda z: z.pop("presence"), "no 'presence'", "missing-presence")
    track(lambda z: z.update(format_version=np.int64(99)), "version 99", "format-version")
    track(lambda z: z.update(presence=z["presence"][:2]), "disagree", "short-presence")
    track(lambda z: z.update(landmarks=z["landmarks"].astype(str)), "expected numbers", "string-landmarks")
    track(lambda z: z.update({k: v[:0] for k, v in z.items() if k in ("landmarks", "raw_landmarks", "presence",
                                                                      "timestamps")}), "no frames", "zero-frames")
    c += [
        Case("track-pickled", ["solve", "bad.npz", "-o", "out/p.npz"], "Python objects", files={"bad.npz": pickled}),
        Case("track-is-mp4", ["solve", "clip.mp4", "-o", "out/p.npz"], "not an .npz archive"),
        Case("track-junk", ["solve", "bad.npz", "-o", "out/p.npz"], "not an .npz archive",
             files={"bad.npz": text(os.urandom(3000))}),
        Case("track-truncated", ["solve", "bad.npz", "-o", "out/p.npz"], "cannot read track file",
             files={"bad.npz": copy_of("track.npz", 0.5)}),
    ]
    # Malformed rigs (preview reads them).
    for id_, edit, match in [
        ("nan-deltas", lambda z: z.update(deltas=z["deltas"] * np.nan), "NaN"),
        ("faces-out-of-range", lambda z: z.update(faces=z["faces"] + 10), "triangle indices"),
        ("names-short", lambda z: z.update(names=z["names"][:1]), "names"),
        ("neutral-2-columns", lambda z: z.update(neutral=z["neutral"][:, :2]), "expected vertices of shape"),
        ("part-index", lambda z: z.update(face_part=z["face_part"] + 5), "part index"),
        ("no-parts", lambda z: z.update(part_names=z["part_names"][:0]), "names no parts"),
    ]:
        c.append(Case(f"rig-{id_}", PREVIEW + ["--rig", "bad.npz", "-o", "out/p.mp4"], match,
                      files={"bad.npz": npz_edit("rig.npz", edit)}))
    c.append(Case("rig-pickled", PREVIEW + ["--rig", "bad.npz", "-o", "out/p.mp4"], "Python objects",
                  files={"bad.npz": pickled}))
    c.append(Case("rig-mesh-without-shapes", PREVIEW + ["--rig", "mesh.obj", "-o", "out/p.mp4"], "no expressions"))
    # 5. Values out of range: refused by the parser (exit 2) or up front.
    for id_, argv in [
        ("preview-head-turn-nan", PREVIEW + ["--head-turn", "nan", "-o", "out/p.mp4"]),
        ("preview-fps-inf", PREVIEW + ["--fps", "inf", "-o", "out/p.mp4"]),
        ("preview-fps-1e6", PREVIEW + ["--fps", "1e6", "-o", "out/p.mp4"]),
        ("preview-seconds-1e9", ["preview", "--seconds", "1e9", "-o", "out/p.mp4"]),
        ("preview-samples-3", PREVIEW + ["--samples", "3", "-o", "out/p.mp4"]),
        ("synth-seed-negative", ["synth", "--seed", "-1", "-o", "out/sy"]),
        ("synth-random-state-huge", ["synth", "--random-state", str(2 ** 40), "-o", "out/sy"]),
        ("synth-fps-zero", ["synth", "--fps", "0", "-o", "out/sy"]),
        ("synth-seconds-nan", ["synth", "--seconds", "nan", "-o", "out/sy"]),
        ("synth-size-tiny", ["synth", "--size", "8x8", "-o", "out/sy"]),
        ("jiggle-layers-1000", JIGGLE + ["--layers", "1000", "-o", "out/j.mp4"]),
        ("jiggle-substeps-0", JIGGLE + ["--substeps", "0", "-o", "out/j.mp4"]),
        ("jiggle-iterations-1e5", JIGGLE + ["--iterations", "100000", "-o", "out/j.mp4"]),
        ("jiggle-stiffness-inf", JIGGLE + ["--stiffness", "inf", "-o", "out/j.mp4"]),
        ("track-face-99", ["track", "clip.mp4", "--face", "99", "-o", "out/t.npz"]),
        ("track-face-negative", ["track", "clip.mp4", "--face", "-1", "-o", "out/t.npz"]),
        ("track-min-cutoff-nan", ["track", "clip.mp4", "--min-cutoff", "nan", "-o", "out/t.npz"]),
        ("animate-beta-nan", ["animate", "clip.mp4", "--beta", "nan", "-o", "out/a.mp4"]),
        ("animate-beta-negative", ["animate", "clip.mp4", "--beta", "-1", "-o", "out/a.mp4"]),
        ("animate-beta-inf", ["animate", "clip.mp4", "--beta", "inf", "-o", "out/a.mp4"]),
        ("animate-frequency-nan", ["animate", "clip.mp4", "--frequency", "nan", "-o", "out/a.mp4"]),
        ("animate-start-nan", ["animate", "clip.mp4", "--start", "nan", "-o", "out/a.mp4"]),
        ("animate-neutral-inf", ["animate", "clip.mp4", "--neutral", "0:inf", "-o", "out/a.mp4"]),
        ("animate-csv-fps-nan", ["animate", "clip.mp4", "--csv-fps", "nan", "-o", "out/a.mp4"]),
        ("animate-density-negative", ["animate", "clip.mp4", "--density", "-1", "-o", "out/a.mp4"]),
        ("animate-layout", ["animate", "clip.mp4", "--layout", "grid", "-o", "out/a.mp4"]),
    ]:
        c.append(Case(id_, argv, r"argument .*(must be|expected|invalid choice)", code=2))
    c += [
        Case("animate-end-before-start", ["animate", "clip.mp4", "--start", "1", "--end", "0.5", "-o", "out/a.mp4"],
             "must be after --start"),
        # A shell thicker than the face leaves no tissue free to move (its frequency would be NaN).
        Case("animate-thickness-whole-head", ["animate", "clip.mp4", "--thickness", "0.2", "-o", "out/a.mp4"],
             "none is left free to move.*thinner --thickness"),
        Case("preview-unknown-expression", PREVIEW[:1] + ["--expressions", "smirk", "--seconds", "0.1", "-o",
                                                          "out/p.mp4"], "unknown expression 'smirk'"),
        Case("assets-wheels-missing", ["assets", "--force", "--wheels", "/nonexistent"], "not a folder"),
        Case("clone-rig-output-suffix", ["clone", "--target", "mesh.obj", "-o", "out/c.txt"], "a rig is written as"),
    ]
    # 6. JSON and .npy side files that are malformed.
    def beta(id_, content, match):
        name = "b.npy" if isinstance(content, bytes) or callable(content) else "b.json"
        maker = content if callable(content) else text(content)
        c.append(Case(f"beta-{id_}", ["animate", "clip.mp4", "--beta", name, "-o", "out/a.mp4"], match,
                      files={name: maker}))

    beta("json-list", "[1, 2, 3]", "not an object")
    beta("region-without-radius", json.dumps({"regions": [{"centre": [0, 0, 0], "beta": 2}]}), "'radius'")
    beta("centre-two-values", json.dumps({"regions": [{"centre": [0, 0], "radius": 1, "beta": 2}]}), r"\[x, y, z\]")
    beta("beta-string", json.dumps({"regions": [{"part": "skin", "beta": "high"}]}), "not a number")
    beta("unknown-part", json.dumps({"regions": [{"part": "tail", "beta": 2}]}), "names part 'tail'")
    beta("not-json", "{beta: 2", "not valid JSON")
    beta("nan", '{"default": NaN}', "not valid JSON")
    beta("npy-wrong-length", lambda a, p: np.save(p, np.ones(7)), "expected .* numbers")
    beta("npy-object", lambda a, p: np.save(p, np.array([{}], dtype=object), allow_pickle=True), "holds object")
    beta("npy-junk", lambda a, p: p.write_bytes(b"\x93NUMPY junk"), "not a .npy array")
    for id_, content, match in [
        ("non-integers", {"vertices": [0.5, 1.5]}, "integer indices"),
        ("strings", {"nodes": ["a"]}, "integer indices"),
        ("out-of-range", {"vertices": [10 ** 6]}, "must lie in"),
        ("huge", {"vertices": [10 ** 30]}, "must lie in"),
        ("list", [1, 2], "expected"),
    ]:
        c.append(Case(f"boundary-{id_}", JIGGLE + ["mesh.obj", "--boundary", "b.json", "-o", "out/j.mp4"], match,
                      files={"b.json": text(json.dumps(content))}))
    for id_, content, match in [
        ("list", [1], "expected"), ("pairs-dict", {"pairs": {"a": 1}}, "not a list"),
        ("pair-number", {"pairs": [3]}, "needs a 'source'"), ("not-json", "{", "not valid JSON"),
    ]:
        c.append(Case(f"pairs-{id_}", ["clone", "--target", "mesh.obj", "--correspondences", "c.json",
                                       "-o", "out/c.npz"], match,
                      files={"c.json": text(content if isinstance(content, str) else json.dumps(content))}))
    # Physics files (physrig studio's) that are malformed or for another character.
    physics = {"physrig": "physics", "version": 1, "vertices": 4}
    for id_, content, match in [
        ("frequency-negative", dict(physics, frequency=-1), "frequency must be a number from"),
        ("beta-short", dict(physics, beta=[1, 2]), "beta must be a number or 4 numbers"),
        ("fixed-and-free", dict(physics, fixed=[1], free=[1]), "both fixed and free"),
        ("fixed-out-of-range", dict(physics, fixed=[9]), "vertex indices from 0 to 3"),
        ("not-physics", {"frequency": 5}, "not a physrig physics file"),
        ("version", dict(physics, version=7), "version 7"),
    ]:
        c.append(Case(f"physics-{id_}", JIGGLE + ["mesh.obj", "--physics", "p.json", "-o", "out/j.mp4"], match,
                      files={"p.json": text(json.dumps(content))}))
    c.append(Case("physics-another-character", ["animate", "clip.mp4", "--physics", "p.json", "-o", "out/a.mp4"],
                  "painted on a character of 4 vertices", files={"p.json": text(json.dumps(physics))}))
    c.append(Case("physics-o-is-physics", ["animate", "clip.mp4", "--physics", "p.json", "-o", "out/a.mp4",
                                           "--csv", "p.json"], CLOBBER, files={"p.json": text(json.dumps(physics))}))
    return c


CASES = _cases()


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    return build_assets(tmp_path_factory.mktemp("hostile_assets"))


def _prepare(case: Case, assets, work):
    work.mkdir()
    for name, path in assets.items():
        shutil.copy(path, work / name)
    for name, make in case.files.items():
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        make(assets, work / name)
    return [str(a).replace("{abs}", str(work)) for a in case.argv]


def _check(case: Case, code, err, before, work):
    assert code == case.code, err
    assert_one_line(err, case.match, "warning" if case.code == 0 else "error")
    after = snapshot(work)
    assert {k: v for k, v in after.items() if k in before} == before, "an input changed"
    assert set(after) - set(before) == set(case.expect), f"left behind: {sorted(set(after) - set(before))}"


def test_cases_are_many_and_distinct():
    assert len(CASES) >= 100 and len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input(case, assets, tmp_path, capfd, monkeypatch):
    work = tmp_path / "w"
    argv = _prepare(case, assets, work)
    monkeypatch.chdir(work)
    before = snapshot(work)
    code, out, err = run_cli(argv, capfd)
    _check(case, code, err, before, work)


# ---------------------------------------------------------------- the machine around the command


def _run_case(case: Case, assets, tmp_path, capfd, monkeypatch, env=None, extra=()):
    work = tmp_path / "w"
    argv = _prepare(case, assets, work)
    monkeypatch.chdir(work)
    for key, value in (env or {}).items():
        monkeypatch.setenv(key, str(value))
    before = {**snapshot(work), **{f"extra/{k}": v for root in extra for k, v in snapshot(root).items()}}
    code, out, err = run_cli(argv, capfd)
    after_extra = {f"extra/{k}": v for root in extra for k, v in snapshot(root).items()}
    assert {k: v for k, v in after_extra.items()} == {k: v for k, v in before.items() if k.startswith("extra/")}
    _check(case, code, err, {k: v for k, v in before.items() if not k.startswith("extra/")}, work)
    return out


ANIMATE_SMALL = ["animate", "clip.mp4", "--layout", "render", "--no-physics", "-o", "out/a.mp4"]


def test_cache_home_that_is_a_file(assets, tmp_path, capfd, monkeypatch):
    (tmp_path / "home").write_text("not a folder")
    _run_case(Case("home-file", ANIMATE_SMALL, "PHYSRIG_HOME .* is a file"), assets, tmp_path, capfd, monkeypatch,
              env={"PHYSRIG_HOME": tmp_path / "home"})


def test_cache_home_under_proc(assets, tmp_path, capfd, monkeypatch):
    _run_case(Case("home-proc", ANIMATE_SMALL, "PHYSRIG_HOME /proc/physrig cannot be created"), assets, tmp_path,
              capfd, monkeypatch, env={"PHYSRIG_HOME": "/proc/physrig"})


def test_cache_folder_replaced_by_a_file_runs_without_cache(assets, tmp_path, capfd, monkeypatch):
    home = cache_home_with_assets(tmp_path / "home", BUILT, copy=True)
    (home / "animate").write_text("not a folder")
    _run_case(Case("cache-file", ANIMATE_SMALL, "stage cache .* cannot be written", code=0,
                   expect=("out/a.mp4", "out/a.report.json")), assets, tmp_path, capfd, monkeypatch,
              env={"PHYSRIG_HOME": home})


def test_read_only_cache_home_runs_without_cache(assets, tmp_path, capfd, monkeypatch):
    home = cache_home_with_assets(tmp_path / "home", BUILT, copy=True)
    with readonly_bind(home, tmp_path / "ro_home") as ro:
        _run_case(Case("home-ro", ANIMATE_SMALL, "stage cache .* cannot be written", code=0,
                       expect=("out/a.mp4", "out/a.report.json")), assets, tmp_path, capfd, monkeypatch,
                  env={"PHYSRIG_HOME": ro}, extra=(ro,))


def test_truncated_cached_model(assets, tmp_path, capfd, monkeypatch):
    home = cache_home_with_assets(tmp_path / "home", BUILT, copy=True)
    model = home / "face_landmarker" / "face_landmarks_detector.onnx"
    model.write_bytes(model.read_bytes()[:5000])
    _run_case(Case("onnx-cut", ["track", "clip.mp4", "-o", "out/t.npz"], r"model .* is damaged.*assets --force"),
              assets, tmp_path, capfd, monkeypatch, env={"PHYSRIG_HOME": home})


@pytest.mark.parametrize("argv, room", [
    (["animate", "clip.mp4", "--no-physics", "--layout", "render", "-o", "full/a.mp4", "--glb", "full/a.glb"], None),
    (["animate", "clip.mp4", "--layout", "render", "-o", "full/a.mp4", "--pc2", "full/a.pc2"], 700_000),
    (["animate", "clip.mp4", "--no-physics", "--layout", "render", "-o", "full/a.mp4", "--csv", "full/a.csv"], 90_000),
    (["solve", "track.npz", "-o", "full/p.npz", "--csv", "full/p.csv"], 40_000),
    (["synth", "-o", "full/sy", "--seconds", "2", "--size", "320x240"], 80_000),
    (["track", "clip.mp4", "-o", "full/t.npz", "--overlay", "full/o.mp4"], 100_000),
    (["clone", "--target", "canonical.obj", "--scale", "0.01", "-o", "full/c.glb"], 20_000),
], ids=["animate-glb", "animate-pc2", "animate-csv", "solve", "synth", "track-overlay", "clone"])
def test_disk_full(argv, room, assets, tmp_path, capfd, monkeypatch):
    """A 2 MiB file system fills up mid-command (``room``: the bytes left free on it, so that
    the first outputs fit and a later one does not): one line, exit 1, nothing of the run left."""
    from physrig.paths import face_model_dir
    from tracking import canonical_face

    monkeypatch.chdir(tmp_path)
    with tmpfs(tmp_path / "full"):
        if room is not None:
            st = os.statvfs(tmp_path / "full")
            (tmp_path / "full" / "ballast").write_bytes(b"\0" * (st.f_bavail * st.f_frsize - room))
        for name, path in assets.items():
            shutil.copy(path, tmp_path / name)
        if "canonical.obj" in argv:
            V, F = canonical_face(face_model_dir())
            (tmp_path / "canonical.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V)
                                                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
        before = snapshot(tmp_path / "full")
        code, out, err = run_cli(argv, capfd)
        assert code == 1, err
        assert_one_line(err, "no space left on the device")
        assert snapshot(tmp_path / "full") == before


def test_read_only_output_folder(assets, tmp_path, capfd, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(assets["track.npz"], tmp_path / "track.npz")
    with tmpfs(tmp_path / "ro", readonly=True):
        code, out, err = run_cli(["solve", "track.npz", "-o", "ro/p.npz"], capfd)
        assert code == 1
        assert_one_line(err, "cannot write performance file .*(permission denied|read-only)")
        assert not list((tmp_path / "ro").iterdir())


def _mixed_folder(assets, path):
    import cv2

    path.mkdir()
    for i, size in enumerate([(240, 320), (240, 320), (200, 300)]):
        cv2.imwrite(str(path / f"{i:03d}.png"), np.full(size + (3,), 128, np.uint8))


@pytest.mark.parametrize("argv", [["track", "imgs", "-o", "out/t.npz", "--overlay", "out/o.mp4"],
                                  ["animate", "imgs", "--no-physics", "-o", "out/a.mp4"]], ids=["track", "animate"])
def test_image_folder_of_mixed_sizes(argv, assets, tmp_path, capfd, monkeypatch):
    _run_case(Case("mixed", argv, r"(decode stage: )?image .*002\.png is 300x200, the folder's first 320x240",
                   files={"imgs": _mixed_folder}), assets, tmp_path, capfd, monkeypatch)


def test_truncated_video_is_said(assets, tmp_path, capfd, monkeypatch):
    """A cut MP4 still tracks what it holds, and says how much was left out."""
    out = _run_case(Case("cut", ["track", "cut.mp4", "-o", "out/t.npz"],
                         r"cut\.mp4: \d+ frames decoded of the 22 its container claims", code=0,
                         files={"cut.mp4": _cut_mp4}, expect=("out/t.npz",)), assets, tmp_path, capfd, monkeypatch)
    assert "wrote out/t.npz" in out


def _cut_mp4(assets, path):
    """The clip with its last third of frames' bytes gone (moov at the front: +faststart)."""
    data = assets["clip.mp4"].read_bytes()
    path.write_bytes(data[:int(len(data) * 0.6)])


def test_odd_frame_size_is_said(assets, tmp_path, capfd, monkeypatch):
    import av

    _run_case(Case("odd", PREVIEW + ["--rig", "rig.npz", "--size", "65x49", "-o", "out/p.mp4"],
                   r"65x49 are written as 66x50", code=0, expect=("out/p.mp4",)), assets, tmp_path, capfd, monkeypatch)
    with av.open(str(tmp_path / "w" / "out" / "p.mp4")) as c:
        assert (c.streams.video[0].width, c.streams.video[0].height) == (66, 50)


def test_jiggle_on_a_huge_mesh_is_refused_at_once(assets, tmp_path, capfd, monkeypatch):
    """A closed mesh of 1.3 M triangles: refused before its tetrahedra are built (it once took 17 GB)."""
    import resource
    import time

    from rig import Rig, write_glb

    a = np.linspace(0, 2 * np.pi, 801)[:-1]
    b = np.linspace(0.01, np.pi - 0.01, 801)
    V = np.stack([np.outer(np.sin(b), np.cos(a)), np.outer(np.sin(b), np.sin(a)), np.outer(np.cos(b), np.ones_like(a))],
                 axis=-1).reshape(-1, 3) * 0.1
    i, j = np.meshgrid(np.arange(800), np.arange(800), indexing="ij")
    q = np.stack([i * 800 + j, i * 800 + (j + 1) % 800, (i + 1) * 800 + (j + 1) % 800, (i + 1) * 800 + j], -1).reshape(-1, 4)
    F = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    write_glb(tmp_path / "big.glb", Rig(V, np.zeros((0, len(V), 3)), [], F))
    files = {"big.glb": lambda a_, p: shutil.copy(tmp_path / "big.glb", p)}
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    clock = time.perf_counter()
    _run_case(Case("big", JIGGLE + ["big.glb", "-o", "out/j.mp4"], "would have .* tetrahedra, more than", files=files),
              assets, tmp_path, capfd, monkeypatch)
    assert time.perf_counter() - clock < 20
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 2_000_000  # KiB: under 2 GB more
