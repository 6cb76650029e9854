"""Reliability, second round: results are never replaced silently, output locations are
checked before the work, operating-system errors and closed pipes are one line (or quiet), and
parameter values are checked from the constructors' annotations."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ._helpers import cli, user_error

ROWS = "".join(f"{f},-1,{10 + 3 * f},20,20,20,0.9,-1,-1,-1\n" for f in range(1, 6))


def _det(path: Path, rows: str = ROWS) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(rows)
    return path


# -- 1. results are never replaced silently -------------------------------------------------------


def test_two_inputs_with_one_sequence_name_are_refused_before_any_work(tmp_path, capsys):
    dets = tmp_path / "dets"
    _det(dets / "A.txt")
    _det(dets / "A" / "det" / "det.txt")
    code, _, err = cli(capsys, "track", "--detections", dets, "--out", tmp_path / "out")
    user_error(code, err, "A.txt", str(dets / "A.txt"), str(dets / "A" / "det" / "det.txt"))
    assert not (tmp_path / "out").exists()


def test_a_det_txt_outside_a_det_folder_is_named_after_its_folder(tmp_path, capsys):
    """<flight>/<camera>/det.txt is <camera>: two cameras of one flight do not collide."""
    out = tmp_path / "out"
    for camera in ("cam1", "cam2"):
        path = _det(tmp_path / "flight7" / camera / "det.txt")
        code, _, err = cli(capsys, "track", "--detections", path, "--out", out, "--no-progress")
        assert code == 0, err
    assert sorted(p.name for p in out.glob("*.txt")) == ["cam1.txt", "cam2.txt"]


def test_an_existing_result_file_is_not_replaced_without_being_asked(tmp_path, capsys):
    out = tmp_path / "out"
    first = _det(tmp_path / "f1" / "cam" / "det.txt")
    assert cli(capsys, "track", "--detections", first, "--out", out, "--no-progress")[0] == 0
    before = (out / "cam.txt").read_bytes()
    other = "".join(f"{f},-1,{200 - 3 * f},80,30,30,0.9,-1,-1,-1\n" for f in range(1, 6))
    second = _det(tmp_path / "f2" / "cam" / "det.txt", other)
    code, _, err = cli(capsys, "track", "--detections", second, "--out", out, "--no-progress")
    user_error(code, err, "exist already", "cam.txt", "--resume", "--overwrite")
    assert (out / "cam.txt").read_bytes() == before  # kept
    code, _, err = cli(
        capsys, "track", "--detections", second, "--out", out, "--overwrite", "--no-progress"
    )
    assert code == 0 and (out / "cam.txt").read_bytes() != before  # replaced, as asked


def _eval_inputs(tmp_path: Path) -> tuple[Path, Path]:
    from stcmot.synth import SynthConfig, synthesize

    gt = tmp_path / "gt"
    synthesize(gt, SynthConfig(sequences=3, frames=3, size=(160, 96), seed=4))
    results = tmp_path / "results"
    results.mkdir()
    for ann in sorted((gt / "annotations").glob("*.txt")):
        (results / ann.name).write_text(ann.read_text())  # the GT as results: all matched
    return gt, results


def test_a_closed_stdout_ends_quietly_and_the_json_is_still_written(tmp_path):
    gt, results = _eval_inputs(tmp_path)
    report = tmp_path / "report.json"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stcmot.cli",
            "eval",
            "--gt",
            str(gt),
            "--results",
            str(results),
            "--json",
            str(report),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    proc.stdout.close()  # `| head -0`: the reader is gone before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert report.is_file() and '"overall"' in report.read_text()


# -- 2. output locations are checked before the work; OS errors are one line ---------------------


def test_output_locations_in_the_way_are_refused_before_the_work(tmp_path, capsys):
    gt, results = _eval_inputs(tmp_path)
    folder = tmp_path / "a_folder"
    folder.mkdir()
    code, out, err = cli(capsys, "eval", "--gt", gt, "--results", results, "--json", folder)
    user_error(code, err, "--json", "a folder is in the way", str(folder))
    assert out == ""  # nothing was evaluated
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    code, _, err = cli(
        capsys, "track", "--detections", _det(tmp_path / "d" / "s.txt"), "--out", a_file / "sub"
    )
    user_error(code, err, "--out", "a file is in the way", str(a_file))
    code, _, err = cli(capsys, "synth", "--out", a_file, "--sequences", "1", "--frames", "1")
    user_error(code, err, "--out", "a file is in the way")


def test_an_operating_system_error_is_one_line_naming_the_path(tmp_path, capsys):
    """An OSError that escapes a verb (here: a recipe named by a path into a file) is one line
    with the path and the cause, not a traceback."""
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    code, _, err = cli(capsys, "list", "--import", str(blocker / "mine.py"), "heads")
    line = user_error(code, err, "mine.py")
    assert "Traceback" not in line


def test_a_read_only_folder_is_refused_before_the_work(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    try:
        probe = ro / "probe"
        try:
            probe.write_text("x")
            probe.unlink()
            pytest.skip("this user can write a 0o555 folder (root): no read-only folder here")
        except OSError:
            pass
        code, _, err = cli(
            capsys, "track", "--detections", _det(tmp_path / "d" / "s.txt"), "--out", ro / "out"
        )
        user_error(code, err, "--out", "cannot write here", str(ro))
    finally:
        os.chmod(ro, 0o755)


# -- 3. parameter values are checked from the constructors' annotations --------------------------


@pytest.mark.parametrize(
    ("override", "field", "expected"),
    [
        ("tracker.track_thresh=abc", "tracker.track_thresh", "expected float or null"),
        ("tracker={name: sort, max_age: abc}", "tracker.max_age", "expected int"),
        ("model.decode.top_k=abc", "model.decode.top_k", "expected int"),
        ("trainer.max_steps=abc", "trainer.max_steps", "expected int"),
        ("trainer.max_epochs=-3", "trainer.max_epochs", "an integer >= -1"),
        (
            "model.backbone={name: tiny, out_channels: abc}",
            "model.backbone.out_channels",
            "expected int",
        ),
        ("tracker.per_class=3", "tracker.per_class", "expected bool"),
    ],
)
def test_a_value_of_the_wrong_type_or_range_is_refused_with_its_key(
    tmp_path, capsys, override, field, expected
):
    code, _, err = cli(
        capsys, "fit", "--recipe", "synthetic", override, f"run.root={tmp_path}/runs"
    )
    user_error(code, err, f"{field}:", expected, "command line")
    assert not (tmp_path / "runs").exists()
    code, _, err = cli(capsys, "print-recipe", "synthetic", override)
    user_error(code, err, f"{field}:", expected)


def test_random_overrides_of_plugin_and_trainer_keys_build_or_give_one_line(tmp_path, capsys):
    """A small fuzz: wrong-typed values for every option of the recipe's tracker and backbone
    and the common trainer counts either load or give one error line naming the key."""
    import inspect

    from stcmot.trackers import TRACKERS

    keys = [f"tracker.{k}" for k in inspect.signature(TRACKERS.get("bytetrack")).parameters]
    keys += ["trainer.max_epochs", "trainer.max_steps", "trainer.log_every_n_steps"]
    from stcmot import StcmotError, load_recipe

    built = 0
    for key in keys:
        for value in ("abc", "[1, 2]", "{a: 1}", "-7", "1e9"):
            code, out, err = cli(capsys, "print-recipe", "synthetic", f"{key}={value}")
            if code != 0:  # one line naming the parameter (and its section's file:line)
                user_error(code, err, key.split(".")[0], key.split(".")[-1])
                continue
            # a recipe that validates builds its tracker (or says why in one line)
            cfg = load_recipe("synthetic", [f"{key}={value}"])
            try:
                TRACKERS.build(cfg.tracker)
                built += 1
            except StcmotError as exc:
                assert "\n" not in str(exc)
    assert built > 0  # the fuzz reached the build for the values that fit


# -- 4. mistakes no longer accepted silently ------------------------------------------------------


def test_a_duplicate_recipe_key_is_refused_naming_both_lines(tmp_path, capsys):
    recipe = tmp_path / "mine.yaml"
    recipe.write_text("base: synthetic\ndata:\n  batch_size: 2\n  batch_size: 4\n")
    code, _, err = cli(capsys, "print-recipe", recipe)
    user_error(code, err, f"{recipe}:4", "data.batch_size", "duplicate key", "also on line 3")
    recipe.write_text("base: synthetic\noptim: {lr: 1.0e-3}\noptim: {lr: 2.0e-3}\n")
    code, _, err = cli(capsys, "print-recipe", recipe)
    user_error(code, err, f"{recipe}:3", "duplicate key 'optim'", "also on line 2")


def test_a_recipe_in_a_legacy_encoding_is_one_line(tmp_path, capsys):
    recipe = tmp_path / "latin1.yaml"
    recipe.write_bytes("base: synthetic\nname: caf\xe9\n".encode("latin-1"))
    code, _, err = cli(capsys, "print-recipe", recipe)
    user_error(code, err, str(recipe), "not UTF-8")


def test_eval_of_a_ground_truth_root_without_sequences_is_an_error(tmp_path, capsys):
    gt = tmp_path / "gt"
    (gt / "annotations").mkdir(parents=True)
    (gt / "sequences").mkdir()
    results = tmp_path / "results"
    results.mkdir()
    code, out, err = cli(capsys, "eval", "--gt", gt, "--results", results)
    user_error(code, err, "nothing to score")


# -- 5. one checkpoint loading path --------------------------------------------------------------


def test_resume_from_a_truncated_or_foreign_checkpoint_is_one_line(tmp_path, capsys):
    import torch

    run = tmp_path / "runs" / "fit" / "r"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text("base: synthetic\n")
    last = run / "checkpoints" / "last.ckpt"
    last.write_bytes(b"PK\x03\x04 truncated")
    code, _, err = cli(capsys, "fit", "--resume", run)
    user_error(code, err, str(last), "truncated, corrupt or not a torch file")
    torch.save({"hyper_parameters": {"recipe": [1, 2]}, "state_dict": {}}, last)
    code, _, err = cli(capsys, "fit", "--resume", run)
    user_error(code, err, str(last), "not a mapping")
    code, _, err = cli(capsys, "export", "--ckpt", last, "--out", tmp_path / "m.onnx")
    user_error(code, err, str(last), "not a mapping")


def test_hidden_files_are_not_sequences(tmp_path, capsys):
    """macOS ._X.txt and other dot-files in annotation, result and detection folders are
    ignored, as the frame reader already ignores them."""
    from stcmot import load_sequences

    gt, results = _eval_inputs(tmp_path)
    (gt / "annotations" / "._synth_0000.txt").write_bytes(b"\x00\x05\x16\x07 mac metadata")
    (results / "._synth_0000.txt").write_bytes(b"\x00\x05\x16\x07")
    assert [s.name for s in load_sequences(gt, require_images=False)] == [
        "synth_0000",
        "synth_0001",
        "synth_0002",
    ]
    code, _, err = cli(capsys, "eval", "--gt", gt, "--results", results)
    assert code == 0 and not any("._" in line for line in err), err
    dets = tmp_path / "dets"
    _det(dets / "seq.txt")
    (dets / "._seq.txt").write_bytes(b"\x00\x05")
    code, _, err = cli(
        capsys, "track", "--detections", dets, "--out", tmp_path / "o", "--no-progress"
    )
    assert code == 0 and sorted(p.name for p in (tmp_path / "o").glob("*.txt")) == ["seq.txt"]


def test_a_checkpoint_with_non_finite_weights_is_refused_at_load(tmp_path, capsys):
    import torch

    from stcmot.cli import main as run

    code = run(
        [
            "fit",
            "--recipe",
            "synthetic",
            f"data.train={tmp_path}/d",
            "data.val=null",
            "data.synth={sequences: 1, frames: 3, size: [160, 96], seed: 1}",
            "data.input_size=[64,96]",
            "model.backbone={name: tiny}",
            "model.head_conv=16",
            "trainer.max_steps=1",
            "callbacks.progress_bar=none",
            "logger=none",
            f"run.root={tmp_path}/runs",
        ]
    )
    assert code == 0
    capsys.readouterr()
    last = tmp_path / "runs" / "fit" / "synthetic" / "checkpoints" / "last.ckpt"
    ckpt = torch.load(last, map_location="cpu", weights_only=False)
    ckpt["state_dict"] = {
        k: v * float("nan") if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()
    }
    torch.save(ckpt, last)
    code, _, err = cli(capsys, "export", "--ckpt", last, "--out", tmp_path / "m.onnx")
    user_error(code, err, str(last), "non-finite weights", "diverged")


def test_a_detection_far_beyond_the_rest_is_refused_with_its_row(tmp_path, capsys):
    dets = _det(tmp_path / "d" / "s.txt", ROWS + "2000000000,-1,1,1,5,5,0.9,-1,-1,-1\n")
    code, _, err = cli(capsys, "track", "--detections", dets, "--out", tmp_path / "o")
    user_error(code, err, f"{dets}:6", "frame 2000000000", "fix the row")
    assert not (tmp_path / "o").exists()


def test_track_resume_without_out_resumes_the_newest_run_of_that_name(
    tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    dets = tmp_path / "d"
    _det(dets / "a.txt")
    code, _, err = cli(capsys, "track", "--detections", dets, "--resume", "--no-progress")
    user_error(code, err, "--resume", "no earlier track run", "--out")
    assert cli(capsys, "track", "--detections", dets, "--no-progress")[0] == 0
    _det(dets / "b.txt")
    code, _, err = cli(capsys, "track", "--detections", dets, "--resume", "--no-progress")
    assert code == 0, err
    results = tmp_path / "runs" / "track" / "detections" / "results"
    assert sorted(p.name for p in results.glob("*.txt")) == ["a.txt", "b.txt"]
    assert not (tmp_path / "runs" / "track" / "detections-2").exists()  # no new folder


def test_an_error_message_shortens_a_huge_token(tmp_path, capsys):
    recipe = tmp_path / "mine.yaml"
    recipe.write_text("base: synthetic\nname: " + "x" * 16000 + "\n")
    code, _, err = cli(capsys, "print-recipe", recipe, "data.batch_size=" + "9" * 16000 + "z")
    line = user_error(code, err, "characters)")
    assert len(line) < 1000


# -- operating-system faults on real file systems (root only: a small tmpfs) ---------------------


def test_a_read_only_file_system_is_refused_before_the_work(tmp_path, capsys, small_fs):
    ro = small_fs(ro=True)
    code, _, err = cli(
        capsys, "track", "--detections", _det(tmp_path / "d" / "s.txt"), "--out", ro / "out"
    )
    user_error(code, err, "--out", "cannot write here", "Read-only file system", str(ro))
    gt, results = _eval_inputs(tmp_path)
    code, out, err = cli(capsys, "eval", "--gt", gt, "--results", results, "--json", ro / "r.json")
    user_error(code, err, "--json", "Read-only file system")
    assert out == ""
    # fit: before the data is written or the network built
    code, _, err = cli(
        capsys,
        "fit",
        "--recipe",
        "synthetic",
        f"run.root={ro}/runs",
        f"data.train={tmp_path}/never",
        "data.val=null",
    )
    user_error(code, err, "run.root", "Read-only file system")
    assert not (tmp_path / "never").exists()


def test_a_full_disk_is_one_line_and_leaves_nothing_half_written(tmp_path, capsys, small_fs):
    full = small_fs(size="16k")
    rows = "".join(
        f"{f},-1,{(7 * k) % 900},{(13 * k) % 500},20,20,0.9,-1,-1,-1\n"
        for f in range(1, 41)
        for k in range(60)
    )
    dets = _det(tmp_path / "d" / "big.txt", rows)  # its results are far larger than 16 KiB
    code, _, err = cli(
        capsys, "track", "--detections", dets, "--out", full / "out", "--no-progress"
    )
    line = user_error(code, err, "No space left on device")
    assert "Traceback" not in line
    left = sorted(p.name for p in (full / "out").iterdir()) if (full / "out").exists() else []
    assert left == [], left  # neither a half result file nor its temporary file


def test_a_bad_value_for_any_recipe_key_loads_or_gives_one_line(capsys):
    """Every leaf key of the resolved synthetic recipe, with values of the wrong kind: the
    recipe either validates or the error is one line."""
    from omegaconf import OmegaConf

    from stcmot import load_recipe

    tree = OmegaConf.to_container(load_recipe("synthetic"), resolve=True)

    def leaves(node, prefix=""):
        for k, v in node.items():
            key = f"{prefix}{k}"
            if isinstance(v, dict) and v and "name" not in v:
                yield from leaves(v, key + ".")
            else:
                yield key

    keys = [k for k in leaves(tree) if k not in ("name", "imports")]
    assert len(keys) > 60
    for key in keys:
        for value in ("abc", "[1, {a: 2}]"):
            code, _, err = cli(capsys, "print-recipe", "synthetic", f"{key}={value}")
            if code != 0:  # one line (a key another one interpolates may be named there)
                user_error(code, err)
