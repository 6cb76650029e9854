"""The synthetic UAV generator: determinism, layout, annotation invariants, pixels, CLI."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stcmot.errors import StcmotError
from stcmot.synth import SynthConfig, add_cli_arguments, generate_sequence, run_cli, synthesize
from stcmot.synth.render import MIN_SIZE

SMALL = SynthConfig(sequences=2, frames=8, size=(256, 160), seed=3)


@pytest.fixture(scope="module")
def sequences():
    """Three 640x384 sequences of 40 frames at the default difficulty, in memory."""
    config = SynthConfig(sequences=3, frames=40, seed=11, night_fraction=0.0)
    return [generate_sequence(config, i) for i in range(config.sequences)]


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    synthesize(tmp_path / "a", SMALL)
    synthesize(tmp_path / "b", SMALL)
    synthesize(tmp_path / "c", SynthConfig(**{**SMALL.__dict__, "seed": 4}))
    a, b, c = (_files(tmp_path / k) for k in "abc")
    assert a.keys() == b.keys()
    assert a == b  # annotations, JPEGs and synth.json byte for byte
    ann = "annotations/synth_0000.txt"
    assert a[ann] and a[ann] != c[ann]


def test_sequence_depends_only_on_seed_and_index():
    one = generate_sequence(SynthConfig(sequences=1, frames=10, size=(256, 160)), 0)
    three = generate_sequence(SynthConfig(sequences=3, frames=10, size=(256, 160)), 0)
    assert one.annotations.equals(three.annotations)
    assert np.array_equal(one.render(5), three.render(5))


def test_layout_and_frames(tmp_path):
    paths = synthesize(tmp_path, SMALL)
    assert paths == [tmp_path / "sequences" / "synth_0000", tmp_path / "sequences" / "synth_0001"]
    for p in paths:
        names = sorted(f.name for f in p.iterdir())
        assert names == [f"{f:07d}.jpg" for f in range(1, SMALL.frames + 1)]
        img = cv2.imread(str(p / names[0]))
        assert img.shape == (160, 256, 3)
        rows = np.loadtxt(tmp_path / "annotations" / f"{p.name}.txt", delimiter=",", ndmin=2)
        assert rows.shape[1] == 10
        assert rows[:, 0].min() >= 1 and rows[:, 0].max() <= SMALL.frames
    assert sorted(q.name for q in tmp_path.iterdir()) == ["annotations", "sequences", "synth.json"]
    meta = json.loads((tmp_path / "synth.json").read_text())
    assert [s["name"] for s in meta["sequences"]] == ["synth_0000", "synth_0001"]
    assert meta["config"]["seed"] == 3


def test_annotation_invariants(sequences):
    for seq in sequences:
        a = seq.annotations
        w, h = seq.size
        obj = a.category > 0
        x1, y1, bw, bh = a.boxes.T
        assert np.all(a.boxes == np.round(a.boxes))  # integer pixels, as VisDrone
        assert np.all((x1 >= 0) & (y1 >= 0) & (x1 + bw <= w) & (y1 + bh <= h))
        assert np.all((bw >= MIN_SIZE) & (bh >= MIN_SIZE))
        # The written box is the unclipped box clipped and rounded; truncation 1 exactly
        # where the unclipped box leaves the image.
        u = seq.unclipped
        clipped = np.round(np.clip(u, 0, [w, h, w, h]))
        assert np.array_equal(a.boxes_xyxy(), clipped.astype(np.float32))
        crosses = (u[:, 0] < 0) | (u[:, 1] < 0) | (u[:, 2] > w) | (u[:, 3] > h)
        assert np.array_equal(a.truncation[obj] == 1, crosses[obj])
        assert set(np.unique(a.truncation[obj])) <= {0, 1}
        assert crosses[obj].any() and (~crosses[obj]).any()
        # Objects: ids >= 1 unique per frame, categories 1..10, score 1.
        assert np.all(a.track_id[obj] >= 1)
        assert np.all((a.category[obj] >= 1) & (a.category[obj] <= 10))
        assert np.all(a.score[obj] == 1)
        pairs = a.frame[obj].astype(np.int64) * 10**6 + a.track_id[obj]
        assert len(np.unique(pairs)) == len(pairs)
        # Ignored regions: id 0, score 0, category 0.
        assert np.all(a.track_id[~obj] == 0) and np.all(a.score[~obj] == 0)
        # Occlusion levels follow the visible fraction of the box.
        vis = seq.visible_fraction[obj]
        expected = np.where(vis > 0.99, 0, np.where(vis >= 0.5, 1, 2))
        assert np.array_equal(a.occlusion[obj], expected.astype(np.float32))
        # Sorted by frame then id, as Annotations documents.
        key = a.frame.astype(np.int64) * 10**6 + a.track_id
        assert np.all(np.diff(key) >= 0)


def test_classes_sizes_and_track_lifetimes(sequences):
    cats = np.concatenate([s.annotations.category for s in sequences])
    boxes = np.concatenate([s.annotations.boxes for s in sequences])
    trunc = np.concatenate([s.annotations.truncation for s in sequences])
    whole = trunc == 0
    assert len(set(np.unique(cats[cats > 0]).tolist())) >= 5
    area = boxes[:, 2] * boxes[:, 3]
    med = {
        c: np.median(area[(cats == c) & whole]) for c in (1, 4, 9) if ((cats == c) & whole).any()
    }
    assert med[1] < med[4]
    if 9 in med:
        assert med[4] < med[9]
    # About 30 objects per frame at density 1 on 640x384.
    per_frame = [
        np.mean(np.bincount(s.annotations.frame[s.annotations.category > 0])[1:]) for s in sequences
    ]
    assert 15 < np.mean(per_frame) < 50
    for seq in sequences:
        a = seq.annotations
        obj = a.category > 0
        ids = a.track_id[obj]
        first = np.array([a.frame[obj][ids == i].min() for i in np.unique(ids)])
        last = np.array([a.frame[obj][ids == i].max() for i in np.unique(ids)])
        assert (first > 1).any(), "no object enters the view"
        assert (last < seq.num_frames).any(), "no object leaves the view"


def test_occlusion_levels_occur(sequences):
    occ = np.concatenate([s.annotations.occlusion[s.annotations.category > 0] for s in sequences])
    counts = np.bincount(occ.astype(int), minlength=3)
    assert counts[0] > counts[1] > 0 and counts[2] > 0


def test_ignored_regions_are_written_and_objects_inside_unlabelled():
    seq = generate_sequence(SynthConfig(sequences=1, frames=20, seed=2, ignored_regions=2), 0)
    a = seq.annotations
    ign = a.take(a.category == 0)
    assert len(ign) > 0
    for f in np.unique(ign.frame):
        mask = np.zeros(seq.size[::-1], np.uint8)
        for x, y, bw, bh in ign.in_frame(int(f)).boxes.astype(int):
            mask[y : y + bh, x : x + bw] = 1
        objs = a.in_frame(int(f))
        objs = objs.take(objs.category > 0)
        for x, y, bw, bh in objs.boxes.astype(int):
            assert mask[y : y + bh, x : x + bw].mean() < 0.5


def test_camera_moves(sequences):
    seq = sequences[0]
    shifts = []
    for f in (2, 10, 20):
        prev = cv2.cvtColor(seq.render(f - 1), cv2.COLOR_BGR2GRAY).astype(np.float32)
        cur = cv2.cvtColor(seq.render(f), cv2.COLOR_BGR2GRAY).astype(np.float32)
        (dx, dy), _ = cv2.phaseCorrelate(prev, cur)
        shifts.append(np.hypot(dx, dy))
    assert min(shifts) > 0.2
    assert not np.allclose(seq.camera.affine[0], seq.camera.affine[-1])


def test_night_is_darker_with_the_same_geometry():
    base = dict(sequences=1, frames=6, size=(320, 192), seed=5, blur_probability=0.0)
    day = generate_sequence(SynthConfig(**base, night_fraction=0.0), 0)
    night = generate_sequence(SynthConfig(**base, night_fraction=1.0), 0)
    assert not day.night and night.night
    assert night.annotations.equals(day.annotations)
    d, n = day.render(3), night.render(3)
    assert n.mean() < 0.6 * d.mean()
    assert n.std() < d.std()  # lower contrast


def test_objects_are_drawn(tmp_path):
    config = SynthConfig(sequences=1, frames=3, seed=7, night_fraction=0.0, blur_probability=0.0)
    synthesize(tmp_path, config)
    seq = generate_sequence(config, 0)
    jpeg = cv2.imread(str(tmp_path / "sequences" / "synth_0000" / "0000002.jpg")).astype(np.float32)
    plate = seq.render(2, objects=False).astype(np.float32)
    a = seq.annotations.in_frame(2)
    cars = (a.category == 4) & (a.occlusion == 0) & (a.truncation == 0)
    assert cars.sum() >= 3
    diffs = [
        np.abs(jpeg[y : y + bh, x : x + bw] - plate[y : y + bh, x : x + bw]).mean()
        for x, y, bw, bh in a.boxes[cars].astype(int)
    ]
    assert np.median(diffs) > 15
    # Away from every object the JPEG is the background plate up to compression noise.
    free = np.ones(plate.shape[:2], bool)
    for x, y, bw, bh in seq.unclipped[seq.annotations.frame == 2].round().astype(int):
        free[max(y - 4, 0) : y + bh + 4, max(x - 4, 0) : x + bw + 4] = False
    assert np.abs(jpeg - plate)[free].mean() < 4


def test_failed_run_leaves_no_sequence(tmp_path, monkeypatch):
    from stcmot.synth import render

    calls = {"n": 0}
    original = render.SynthSequence.render

    def failing(self, frame, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self, frame, **kw)

    monkeypatch.setattr(render.SynthSequence, "render", failing)
    with pytest.raises(KeyboardInterrupt):
        synthesize(tmp_path, SMALL)
    assert not (tmp_path / "sequences" / "synth_0000").exists()
    assert not list((tmp_path / "annotations").iterdir())
    assert not (tmp_path / ".synth-tmp").exists()  # the empty temporary folder is removed too


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_cli_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("size", ["640x", "x384", "640*384", "32x384", "abc"])
def test_cli_bad_size(tmp_path, size):
    with pytest.raises(StcmotError) as err:
        run_cli(_args("--out", str(tmp_path / "o"), "--size", size))
    assert err.value.field == "--size"


def test_cli_bad_values_name_the_option(tmp_path):
    with pytest.raises(StcmotError) as err:
        run_cli(_args("--out", str(tmp_path / "o"), "--difficulty", "1.5"))
    assert err.value.field == "--difficulty"
    with pytest.raises(StcmotError) as err:
        run_cli(_args("--out", str(tmp_path / "o"), "--quality", "0"))
    assert err.value.field == "--quality"


def test_cli_writes_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "synth"
    argv = ["--out", str(out), "--sequences", "2", "--frames", "3", "--size", "128x96"]
    assert run_cli(_args(*argv)) == 0
    assert sorted(p.name for p in (out / "sequences").iterdir()) == ["synth_0000", "synth_0001"]
    with pytest.raises(StcmotError) as err:
        run_cli(_args(*argv))
    assert err.value.field == "--out"
    (out / "notes.txt").write_text("keep me")
    assert (
        run_cli(
            _args(
                "--out",
                str(out),
                "--sequences",
                "1",
                "--frames",
                "3",
                "--size",
                "128x96",
                "--overwrite",
            )
        )
        == 0
    )
    assert sorted(p.name for p in (out / "sequences").iterdir()) == ["synth_0000"]
    assert sorted(p.name for p in (out / "annotations").iterdir()) == ["synth_0000.txt"]
    assert (out / "notes.txt").read_text() == "keep me"
    assert "wrote 1 sequences" in capsys.readouterr().out


def test_config_validation():
    with pytest.raises(StcmotError) as err:
        SynthConfig(difficulty=2.0)
    assert err.value.field == "difficulty"
    with pytest.raises(StcmotError):
        SynthConfig(size=(640, 32))


def test_reader_round_trip(tmp_path):
    from stcmot.data import load_sequences

    synthesize(tmp_path, SMALL)
    read = load_sequences(tmp_path, "visdrone")
    assert [s.name for s in read] == ["synth_0000", "synth_0001"]
    for i, s in enumerate(read):
        ann = generate_sequence(SMALL, i).annotations
        obj = ann.category > 0
        assert s.num_frames == SMALL.frames and s.image_size == SMALL.size
        assert s.annotations.equals(ann.take(obj))
        assert s.ignore.equals(ann.take(~obj))


def test_lookalikes_share_class_and_look():
    seq = generate_sequence(SynthConfig(sequences=1, frames=20, seed=1, lookalike_fraction=0.5), 0)
    assert len(seq.lookalikes) >= 3
    a = seq.annotations
    for i, j in seq.lookalikes:
        assert a.category[a.track_id == i][0] == a.category[a.track_id == j][0]
    actors = seq._actors  # the look itself: same colours and marks
    pairs = actors.lookalikes
    assert np.array_equal(actors.body[pairs[:, 0]], actors.body[pairs[:, 1]])
    assert np.array_equal(actors.pattern[pairs[:, 0]], actors.pattern[pairs[:, 1]])


def test_night_share_over_a_prefix():
    config = SynthConfig(sequences=100, night_fraction=0.3)
    nights = [config.is_night(i) for i in range(100)]
    assert abs(sum(nights) - 30) <= 2
    assert abs(sum(nights[:10]) - 3) <= 1
    assert not any(SynthConfig(night_fraction=0.0).is_night(i) for i in range(20))
    assert all(SynthConfig(night_fraction=1.0).is_night(i) for i in range(20))


def test_ensure_synthesized_is_a_cache_keyed_on_the_config(tmp_path):
    from stcmot.errors import DataWarning
    from stcmot.synth import ensure_synthesized

    root = tmp_path / "train"
    tiny = SynthConfig(sequences=3, frames=2, size=(96, 64), seed=1)
    assert ensure_synthesized(root, tiny) is True
    first = _files(root)
    assert ensure_synthesized(root, tiny) is False  # same settings: kept, byte for byte
    assert _files(root) == first

    # other settings (fewer sequences): regenerated, and the old synth_0002 does not linger
    fewer = SynthConfig(sequences=2, frames=2, size=(96, 64), seed=2)
    with pytest.warns(DataWarning, match="other data.synth settings: generating it again"):
        assert ensure_synthesized(root, fewer) is True
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["synth_0000", "synth_0001"]
    assert json.loads((root / "synth.json").read_text())["config"]["seed"] == 2

    # the same settings written by an older generator (other pixels): generated again
    meta = json.loads((root / "synth.json").read_text())
    meta["version"] = 1
    (root / "synth.json").write_text(json.dumps(meta))
    with pytest.warns(DataWarning, match=r"older generator \(version 1, now \d+\)"):
        assert ensure_synthesized(root, fewer) is True
    assert json.loads((root / "synth.json").read_text())["version"] > 1

    # a killed generation (synth.json is written first, marked incomplete): generated again
    meta = json.loads((root / "synth.json").read_text())
    (root / "synth.json").write_text(json.dumps({**meta, "complete": False}))
    with pytest.warns(DataWarning, match="is incomplete"):
        assert ensure_synthesized(root, fewer) is True
    assert json.loads((root / "synth.json").read_text())["complete"] is True


def test_a_kill_at_any_point_leaves_a_folder_that_is_recognisably_ours(tmp_path, monkeypatch):
    import stcmot.synth as synth

    root = tmp_path / "train"
    calls = []

    def killed(config, i):  # the generator dies while drawing the second sequence
        calls.append(i)
        if i == 1:
            raise KeyboardInterrupt
        return real(config, i)

    real = synth.generate_sequence
    monkeypatch.setattr(synth, "generate_sequence", killed)
    with pytest.raises(KeyboardInterrupt):
        synth.synthesize(root, SynthConfig(sequences=2, frames=2, size=(96, 64)))
    monkeypatch.setattr(synth, "generate_sequence", real)
    marker = synth.read_marker(root)
    assert marker is not None and marker["complete"] is False and calls == [0, 1]
    from stcmot.errors import DataWarning

    with pytest.warns(DataWarning, match="is incomplete"):
        assert synth.ensure_synthesized(root, SynthConfig(sequences=2, frames=2, size=(96, 64)))
    assert synth.read_marker(root)["complete"] is True


@pytest.mark.parametrize("named_like_ours", [False, True])
def test_the_users_own_data_is_never_written_into(tmp_path, named_like_ours):
    from stcmot.errors import StcmotError
    from stcmot.synth import ensure_synthesized, synthesize

    own = tmp_path / "own"
    name = "synth_0000" if named_like_ours else "street"
    (own / "sequences" / name).mkdir(parents=True)
    (own / "annotations").mkdir()
    (own / "annotations" / f"{name}.txt").write_text("1,1,1,1,5,5,1,1,0,0\n")
    before = _files(own)
    tiny = SynthConfig(sequences=1, frames=2, size=(96, 64))
    for write in (lambda: ensure_synthesized(own, tiny), lambda: synthesize(own, tiny)):
        with pytest.raises(StcmotError, match="holds files stcmot synth did not write"):
            write()
    assert _files(own) == before
    # a marker of another program is not ours either
    (own / "synth.json").write_text(json.dumps({"generator": "other", "config": {}}))
    with pytest.raises(StcmotError, match="did not write"):
        ensure_synthesized(own, tiny)


def test_a_missing_folder_is_created_only_when_asked(tmp_path):
    from stcmot.errors import StcmotError
    from stcmot.synth import ensure_synthesized

    tiny = SynthConfig(sequences=1, frames=2, size=(96, 64))
    with pytest.raises(StcmotError, match="does not exist; the recipe's data.synth") as exc:
        ensure_synthesized(tmp_path / "typo", tiny, create=False, what="data.train")
    assert exc.value.field == "data.train" and not (tmp_path / "typo").exists()
    assert ensure_synthesized(tmp_path / "asked", tiny, create=True)


def _ensure_in_child(root: str, seed: int) -> bool:  # runs in a spawned process
    from stcmot.synth import SynthConfig, ensure_synthesized

    return ensure_synthesized(root, SynthConfig(sequences=24, frames=4, size=(160, 96), seed=seed))


def test_ensure_synthesized_from_parallel_processes_writes_the_data_set_once(tmp_path):
    """Parallel fits of one recipe share the data cache: one process writes it, the others
    wait for it and keep it (before the lock, a second writer deleted the first's temp folder)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from stcmot.synth import ensure_synthesized

    root = tmp_path / "train"
    with ProcessPoolExecutor(3, mp_context=multiprocessing.get_context("spawn")) as pool:
        wrote = list(pool.map(_ensure_in_child, [str(root)] * 3, [4] * 3))
    assert sorted(wrote) == [False, False, True]
    reference = tmp_path / "reference"
    assert ensure_synthesized(
        reference, SynthConfig(sequences=24, frames=4, size=(160, 96), seed=4)
    )
    assert _files(root) == _files(reference)
    assert not (root / ".synth-tmp").exists()


def test_ensure_synthesized_fills_an_empty_folder(tmp_path):
    from stcmot.synth import ensure_synthesized

    (tmp_path / "train").mkdir()
    assert ensure_synthesized(tmp_path / "train", SynthConfig(sequences=1, frames=2, size=(96, 64)))
    assert (tmp_path / "train" / "synth.json").is_file()


def test_ensure_synthesized_waits_while_another_holder_has_the_lock(tmp_path, capsys):
    """Deterministic companion of the parallel test: while the lock is held, ensure_synthesized
    neither reads nor writes; it says it waits, then writes once the lock is released."""
    import threading

    from stcmot._io import exclusive_lock
    from stcmot.synth import ensure_synthesized

    root = tmp_path / "train"
    result = []
    with exclusive_lock(root / ".synth-lock"):
        worker = threading.Thread(
            target=lambda: result.append(
                ensure_synthesized(
                    root, SynthConfig(sequences=1, frames=2, size=(96, 64)), progress=True
                )
            )
        )
        worker.start()
        worker.join(timeout=1.0)
        assert worker.is_alive() and not result  # blocked on the lock
        assert [p.name for p in root.iterdir()] == [".synth-lock"]  # nothing written meanwhile
    worker.join(timeout=60)
    assert result == [True] and (root / "synth.json").is_file()
    assert "waiting for another process that is writing" in capsys.readouterr().err


def test_a_folder_whose_marker_is_being_written_is_waited_for_not_refused(tmp_path, capsys):
    """The moment two parallel fits met (seen in the ablation): the first holds the lock and is
    writing synth.json (its temporary file is there, the marker is not yet); the second must
    wait for it, not refuse the folder as someone else's data."""
    import threading

    from stcmot._io import exclusive_lock
    from stcmot.synth import check_owned, ensure_synthesized

    root = tmp_path / "val"
    config = SynthConfig(sequences=1, frames=2, size=(96, 64))
    result = []
    with exclusive_lock(root / ".synth-lock"):
        (root / ".synth.json.k2j4x.tmp").write_text("{")  # atomic_write's file, mid-write
        check_owned(root, what="data.val")  # not refused
        worker = threading.Thread(
            target=lambda: result.append(ensure_synthesized(root, config, what="data.val"))
        )
        worker.start()
        worker.join(timeout=1.0)
        assert worker.is_alive() and not result  # waits for the writer
        (root / ".synth.json.k2j4x.tmp").unlink()  # the writer gave up: the folder is empty
    worker.join(timeout=60)
    assert result == [True] and (root / "synth.json").is_file()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / ".notes.tmp").write_text("x")  # someone's file is still refused
    with pytest.raises(StcmotError, match="holds files stcmot synth did not write"):
        check_owned(tmp_path / "mine", what="data.val")


# -- transient degradation ----------------------------------------------------------------------
def _sharpness(img: np.ndarray) -> float:
    return float(cv2.Laplacian(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.CV_32F).var())


def test_transient_degradation_hits_single_frames_after_clean_ones():
    """``transient_fraction``: frame t is degraded (a blur burst, an exposure dip or a haze
    band) while frame t-1 is clean, the annotations and every other frame are the same as
    without it, and each kind degrades what it should."""
    base = SynthConfig(sequences=1, frames=80, size=(256, 160), seed=81, night_fraction=0.0)
    plain = generate_sequence(base, 0)
    seq = generate_sequence(SynthConfig(**{**base.__dict__, "transient_fraction": 0.3}), 0)
    hit = np.flatnonzero(seq.transient >= 0)
    assert 0.1 * 80 < len(hit) < 0.3 * 80
    assert set(seq.transient[hit]) == {0, 1, 2}  # every kind occurs
    assert 0 not in hit and not np.any(np.diff(hit) == 1)  # never the first, never two in a row
    assert not seq.blurred[hit - 1].any()  # the frame before is not motion-blurred either
    assert np.array_equal(seq.annotations.boxes, plain.annotations.boxes)
    assert np.array_equal(seq.blurred, plain.blurred)
    for f in range(1, 81):
        same = np.array_equal(seq.render(f), plain.render(f))
        assert same == (f - 1 not in hit), f
    for t in hit:
        clean, bad = plain.render(t + 1).astype(np.float32), seq.render(t + 1).astype(np.float32)
        kind = seq.transient[t]
        if kind == 0:  # blur burst: much less fine detail
            assert _sharpness(bad.astype(np.uint8)) < 0.5 * _sharpness(clean.astype(np.uint8))
        elif kind == 1:  # exposure dip: less than half the light
            assert bad.mean() < 0.5 * clean.mean()
        else:  # haze band: part of the view washed towards grey, the rest untouched
            changed = np.abs(bad - clean).max(-1) > 2
            assert 0.25 < changed.mean() < 0.6
    for bad in (1.5, None):
        with pytest.raises(StcmotError, match="0..1"):
            SynthConfig(transient_fraction=bad)


def test_a_cache_written_before_transient_degradation_is_kept(tmp_path):
    from stcmot.synth import ensure_synthesized

    root = tmp_path / "train"
    tiny = SynthConfig(sequences=1, frames=2, size=(96, 64), seed=1)
    assert ensure_synthesized(root, tiny) is True
    meta = json.loads((root / "synth.json").read_text())
    del meta["config"]["transient_fraction"]  # as an earlier stcmot wrote it
    (root / "synth.json").write_text(json.dumps(meta))
    assert ensure_synthesized(root, tiny) is False  # the same data set: not written again
