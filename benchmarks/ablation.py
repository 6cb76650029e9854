"""The paper's Table II ablation on synthetic UAV video: four arms, several training seeds,
mean +- standard deviation and paired differences to the FairMOT baseline.

The arms differ only in the temporal heads (bundled recipes, each ``base: synthetic`` plus one
change):

    fairmot  synthetic-fairmot   no TEBM, no TDRM (Table II row 1)
    tebm     synthetic-tebm      + TEBM             (row 2)
    tdrm     synthetic-tdrm      + TDRM             (row 3)
    stcmot   synthetic           + TEBM + TDRM      (row 4, the README's main job)

and two control arms, run only when asked (``--arms tebm-paper,tebm-psi``):

    tebm-paper  synthetic-tebm-paper  + TEBM, its ``paper`` variant (LayerNorm descriptor)
    tebm-psi    synthetic-tebm-psi    + TEBM's psi block only (no boosting from frame t-1)

For every arm and seed (the recipe's ``seed``: weight init, augmentation and pair sampling; the
training data, the test sets and everything else are fixed) it runs real ``stcmot`` commands:

1. ``stcmot fit`` of the arm's recipe with the schedule's overrides (resumed from the run's
   ``last.ckpt`` with ``fit --resume`` when an earlier, interrupted call left one);
2. ``stcmot track`` of each fixed unseen test set with the run's ``last.ckpt`` and the recipe's
   tracker, and ``stcmot eval --protocol visdrone`` (Task 4b; ``--hota`` when TrackEval is
   installed);
3. writes the scores as one small JSON per run, ``<results>/<schedule>/<arm>-seed<N>.json``
   (atomically). A run whose JSON exists is skipped, so the study can run in pieces, on
   several machines, and be committed run by run.

Then it prints, per test set, each arm's mean +- sample standard deviation over the seeds
(MOTA, IDF1, HOTA, ID switches), each arm's paired difference to ``fairmot`` (same seeds) with a
95 % Student-t confidence interval, and the per-class IDF1 / MOTA means.

The test sets (the recipe's ``data.synth`` size, difficulty and density, seeds training never
saw): the README's 2 scenes (seed 77, 2 x 60 frames), the 8 scenes of benchmarks/synthetic.py
(seed 78, 8 x 30), a night set (seed 79, 8 x 30, every sequence at night), a look-alike
set (seed 80, 8 x 30, half of the objects copy a neighbour's look; the recipe's share is 7.5 %)
and, from the second round, a transient set (seed 81, 8 x 30, ``transient_fraction`` 0.3:
about 20 % of the frames degraded alone after a clean one). A run scored before a test set was
added is scored on it when its checkpoint is still in ``--runs`` (``scored_later`` in its
JSON says with which commit); otherwise the script says so and leaves it.

Usage::

    nice -n 19 python benchmarks/ablation.py --jobs 2         # the whole study, two runs at a time
    python benchmarks/ablation.py --arms fairmot,stcmot --seeds 1
    python benchmarks/ablation.py --report                    # only the table of what is scored
    python benchmarks/ablation.py --schedule tiny --runs /tmp/abl --results /tmp/abl/scores

Schedules: ``main`` is the synthetic recipe's own 12 epochs, in fp32 on every CPU (bf16
autocast where the CPU has it would make runs of different machines incomparable, and is
emulated, several times slower, on AVX2-only CPUs); ``tiny`` is a seconds-long smoke setting
(tiny backbone and data) for the test suite. docs/ablation.md has the results.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from _common import conditions, cpu_model, last_validation, table, write_json  # noqa: E402

ARMS = {
    "fairmot": "synthetic-fairmot",
    "tebm": "synthetic-tebm",
    "tdrm": "synthetic-tdrm",
    "stcmot": "synthetic",
    # controls, not Table II rows (run with --arms): TEBM's paper variant; psi without boosting
    "tebm-paper": "synthetic-tebm-paper",
    "tebm-psi": "synthetic-tebm-psi",
    # second round, one repair each (docs/variants.md, "Repairs"), and the batch regime
    "tebm-ln": "synthetic-tebm-ln",
    "tebm-out": "synthetic-tebm-out",
    "tdrm-cos": "synthetic-tdrm-cos",
    "tebm-b4": "synthetic-tebm-b4",
    "fairmot-b4": "synthetic-fairmot-b4",
    # trained on transient degradation too (the data frame t-1 should help on), and their base
    "fairmot-tr": "synthetic-fairmot-tr",
    "tdrm-cos-tr": "synthetic-tdrm-cos-tr",
}
TABLE_II = ("fairmot", "tebm", "tdrm", "stcmot")  # the study's arms by default
BASELINE = "fairmot"  # what the report pairs every arm with (--baseline: another)
METRICS = ("MOTA", "IDF1", "HOTA", "IDSW")
DIAGNOSTICS = ("DetA", "AssA", "Recall", "Precision")  # where a MOTA / IDF1 change comes from
SMALL_CLASS = "pedestrian"  # the synthetic generator's smallest Task 4b class: 4.5 x 10 px


class StudyError(RuntimeError):
    """A step of a run failed: which run, which step, where its output is."""


@dataclass(frozen=True)
class TestSet:
    """One fixed unseen test set: ``stcmot synth`` settings on top of the recipe's."""

    name: str
    seed: int
    sequences: int
    frames: int
    options: dict = field(default_factory=dict)  # SynthConfig fields (night_fraction, ...)

    def describe(self) -> str:
        extra = "".join(f", {k}={v}" for k, v in self.options.items())
        return f"seed {self.seed}, {self.sequences} x {self.frames} frames{extra}"


STANDARD_TESTS = (
    TestSet("8-scene", 78, 8, 30),
    TestSet("2-scene", 77, 2, 60),
    TestSet("night", 79, 8, 30, {"night_fraction": 1.0}),
    TestSet("look-alike", 80, 8, 30, {"lookalike_fraction": 0.5}),
    # second round: single frames degraded after clean ones (blur bursts, exposure dips, haze
    # bands; about 20 % of the frames), where frame t-1 carries what frame t lost
    TestSet("transient", 81, 8, 30, {"transient_fraction": 0.3}),
)


@dataclass(frozen=True)
class Schedule:
    """A training length: recipe overrides for ``stcmot fit`` (and the test sets it uses)."""

    overrides: tuple[str, ...]
    tests: tuple[TestSet, ...] = STANDARD_TESTS
    data_overrides: bool = False  # True: the schedule brings its own (tiny) training data


SCHEDULES = {
    # the recipe's 12 epochs (240 steps each, lr step at 10), fp32 on every machine
    "main": Schedule(("trainer.precision=32-true",)),
    # seconds: the test suite's smoke setting (tiny backbone, tiny data and test sets)
    "tiny": Schedule(
        (
            "trainer.precision=32-true",
            "data.synth={sequences: 2, frames: 4, size: [160, 96], seed: 3, difficulty: 0.3}",
            "data.input_size=[64,96]",
            "data.max_objects=32",
            "model.backbone={name: tiny}",
            "model.head_conv=16",
            "trainer.max_epochs=1",
            "trainer.limit_train_batches=2",
            "trainer.limit_val_batches=1",
            "trainer.check_val_every_n_epoch=1",
            "callbacks.progress_bar=none",
        ),
        tests=(
            TestSet("8-scene", 78, 2, 3),
            TestSet("night", 79, 1, 3, {"night_fraction": 1.0}),
            TestSet("transient", 81, 1, 3, {"transient_fraction": 0.5}),
        ),
        data_overrides=True,
    ),
}


def _stcmot(*args: str) -> list[str]:
    return [sys.executable, "-m", "stcmot.cli", *args]


_LIVE: set[subprocess.Popen] = set()  # the stcmot steps running now (one per job)
_LIVE_LOCK = threading.Lock()
_STOP = threading.Event()  # set when the study is stopped: no job starts another step


def _run(cmd: list[str], log, env: dict | None = None) -> None:
    """Run one stcmot step; its output goes to ``log`` when that is a file (a parallel job's
    own log), else to this process's stdout. Killed if this thread is interrupted."""
    print("$ " + shlex.join(cmd), file=log, flush=True)
    to_file = log is not sys.stdout and hasattr(log, "fileno")
    with _LIVE_LOCK:
        if _STOP.is_set():
            raise SystemExit(1)
        proc = subprocess.Popen(
            cmd,
            stdout=log if to_file else None,
            stderr=subprocess.STDOUT if to_file else None,
            env=env,
        )
        _LIVE.add(proc)
    try:
        rc = proc.wait()
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
        if proc.poll() is None:  # interrupted here (SIGTERM, Ctrl-C): the step goes too
            proc.kill()
            proc.wait()
    if rc:
        raise subprocess.CalledProcessError(rc, cmd)


def _stop_all() -> None:
    """Stop every running step of a parallel study (its jobs then fail and end)."""
    with _LIVE_LOCK:
        _STOP.set()
        for proc in _LIVE:
            proc.kill()


def _code_commit() -> dict:
    """The commit (and whether the tree had changes) of the stcmot that runs the study."""
    import stcmot

    root = Path(stcmot.__file__).resolve().parents[1]

    def git(*args: str) -> str:
        try:
            out = subprocess.run(
                ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30
            )
        except (OSError, subprocess.TimeoutExpired):
            return ""
        return out.stdout.strip() if out.returncode == 0 else ""

    status = git("status", "--porcelain", "--untracked-files=no")
    return {
        "commit": git("rev-parse", "HEAD") or "unknown",
        "dirty": bool(status),
        "code": str(root),
    }


def _synth_base(recipe_cfg) -> dict:
    from omegaconf import OmegaConf

    synth = OmegaConf.to_container(recipe_cfg.data.synth) if recipe_cfg.data.synth else {}
    keep = ("size", "difficulty", "density")
    return {k: synth[k] for k in keep if k in synth}


def _ensure_test_sets(root: Path, tests, synth_base: dict) -> dict[str, Path]:
    from stcmot.synth import SynthConfig, ensure_synthesized

    paths = {}
    for t in tests:
        config = SynthConfig(
            sequences=t.sequences, frames=t.frames, seed=t.seed, **synth_base, **t.options
        )
        path = root / f"test-{t.name}"
        ensure_synthesized(path, config)
        paths[t.name] = path
    return paths


def _fit(arm: str, seed: int, schedule: Schedule, run_dir: Path, runs: Path, log, env=None) -> dict:
    """Train (or finish training) one arm/seed; returns fit facts."""
    done = run_dir / "fit-done.json"
    if done.is_file():
        return json.loads(done.read_text())
    last = run_dir / "checkpoints" / "last.ckpt"
    start = time.perf_counter()
    if last.is_file():
        _run(_stcmot("fit", "--resume", str(run_dir)), log, env)
        resumed = True
    else:
        if run_dir.exists():  # killed before its first checkpoint: nothing to keep
            shutil.rmtree(run_dir)
        overrides = list(schedule.overrides)
        if schedule.data_overrides:
            overrides += [f"data.train={runs}/data/train", f"data.val={runs}/data/val"]
        _run(
            _stcmot(
                "fit",
                "--recipe",
                ARMS[arm],
                "--name",
                run_dir.name,
                f"run.root={runs}",
                "run.exist_ok=true",
                f"seed={seed}",
                *overrides,
            ),
            log,
            env,
        )
        resumed = False
    facts = {"fit_minutes": (time.perf_counter() - start) / 60, "resumed": resumed}
    write_json(done, facts)
    return facts


def _score(run_dir: Path, tests: dict[str, Path], hota: bool, log, env=None) -> dict:
    """Track every test set with the run's last.ckpt and score it (VisDrone Task 4b)."""
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    scores = {}
    for name, gt in tests.items():
        results = run_dir / "tests" / name
        if results.exists():
            shutil.rmtree(results)
        _run(
            _stcmot(
                "track",
                "--ckpt",
                str(ckpt),
                "--source",
                str(gt),
                "--out",
                str(results),
                "--no-progress",
            ),
            log,
            env,
        )
        report = run_dir / "tests" / f"{name}.json"
        _run(
            _stcmot(
                "eval",
                "--gt",
                str(gt),
                "--results",
                str(results),
                "--protocol",
                "visdrone",
                "--json",
                str(report),
                *(["--hota"] if hota else []),
            ),
            log,
            env,
        )
        doc = json.loads(report.read_text())
        scores[name] = {"overall": doc["overall"], "per_class": doc["per_class"]}
    return scores


def _has_trackeval() -> bool:
    import importlib.util

    return importlib.util.find_spec("trackeval") is not None


def run_study(args, schedule: Schedule, log=sys.stdout) -> None:
    import stcmot
    from stcmot._hardware import resolve_precision

    runs, results = args.runs.resolve(), args.results / args.schedule
    base_cfg = stcmot.load_recipe(ARMS["stcmot"], list(schedule.overrides))
    tests = _ensure_test_sets(runs / "testsets", schedule.tests, _synth_base(base_cfg))
    hota = _has_trackeval()
    code = _code_commit()
    from omegaconf import OmegaConf

    precision = resolve_precision(OmegaConf.to_container(base_cfg.trainer))
    jobs = args.jobs
    threads = max(1, (os.cpu_count() or 1) // jobs)

    def one(arm: str, seed: int) -> None:
        out = results / f"{arm}-seed{seed}.json"
        run_dir = runs / "fit" / f"{args.schedule}-{arm}-seed{seed}"
        print(f"# {arm} seed {seed}: {run_dir}", file=log, flush=True)
        if jobs == 1:
            job_log, env = log, None
            used = int(os.environ.get("OMP_NUM_THREADS") or os.cpu_count() or 1)
        else:  # each job in its own log, its steps on cpus / jobs threads
            (runs / "fit").mkdir(parents=True, exist_ok=True)
            job_log = open(runs / "fit" / f"{run_dir.name}.log", "a", encoding="utf-8")  # noqa: SIM115
            env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
            used = threads
            print(f"# {arm} seed {seed}: its output in {job_log.name}", file=log, flush=True)
        try:
            if out.is_file():  # scored before a test set was added: score the missing ones
                doc = json.loads(out.read_text())
                missing = {n: p for n, p in tests.items() if n not in doc["tests"]}
                scores = _score(run_dir, missing, hota, job_log, env)
                described = {t.name: t.describe() for t in schedule.tests}
                for name, score in scores.items():
                    doc["tests"][name] = {"set": described[name], **score}
                    doc.setdefault("scored_later", {})[name] = {
                        **code,
                        "date": time.strftime("%Y-%m-%d %H:%M"),
                    }
                write_json(out, doc)
                print(f"# {arm} seed {seed}: scored on {', '.join(missing)}", file=log, flush=True)
                return
            fit_facts = _fit(arm, seed, schedule, run_dir, runs, job_log, env)
            scores = _score(run_dir, tests, hota, job_log, env)
        except subprocess.CalledProcessError as exc:
            step = " ".join(str(c) for c in exc.cmd[3:5])  # 'fit --recipe', 'track --ckpt', ...
            where = job_log.name if job_log is not log else "above"
            raise StudyError(
                f"{arm} seed {seed}: stcmot {step} ... exited {exc.returncode}; its output: {where}"
            ) from None
        finally:
            if job_log is not log:
                job_log.close()
        write_json(
            out,
            {
                "arm": arm,
                "recipe": ARMS[arm],
                "seed": seed,
                "schedule": args.schedule,
                "overrides": list(schedule.overrides),
                **code,
                "machine": f"{cpu_model()}, {os.cpu_count()} CPUs",
                "precision": precision,
                "threads": used,
                "jobs": jobs,
                "date": time.strftime("%Y-%m-%d %H:%M"),
                **fit_facts,
                "validation": last_validation(run_dir),
                "tests": {t.name: {"set": t.describe(), **scores[t.name]} for t in schedule.tests},
            },
        )
        print(f"# {arm} seed {seed}: wrote {out}", file=log, flush=True)

    todo = []
    for seed in args.seeds:  # seed-major: a partial study still has complete pairs
        for arm in args.arms:
            out = results / f"{arm}-seed{seed}.json"
            if not out.is_file():
                todo.append((arm, seed))
                continue
            missing = [
                t.name for t in schedule.tests if t.name not in json.loads(out.read_text())["tests"]
            ]
            ckpt = runs / "fit" / f"{args.schedule}-{arm}-seed{seed}" / "checkpoints" / "last.ckpt"
            if not missing:
                print(f"# {arm} seed {seed}: scored ({out}), skipped", file=log, flush=True)
            elif ckpt.is_file():
                todo.append((arm, seed))  # one() scores the missing test sets
            else:
                print(
                    f"# {arm} seed {seed}: scored, but not on {', '.join(missing)}, and its "
                    f"checkpoint is gone ({ckpt}): delete {out} to train it again",
                    file=log,
                    flush=True,
                )
    if jobs == 1:
        for arm, seed in todo:
            one(arm, seed)
        return
    from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait

    pool = ThreadPoolExecutor(max_workers=jobs)
    futures = [pool.submit(one, arm, seed) for arm, seed in todo]
    try:
        done, _ = wait(futures, return_when=FIRST_EXCEPTION)
        failed = [f for f in done if f.exception() is not None]
        if failed:  # let the running jobs finish their run, start no new one
            for f in futures:
                f.cancel()
            wait(futures)
            raise failed[0].exception()
    except BaseException:
        _stop_all()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


# -- the report -------------------------------------------------------------------------------


def load_scores(folder: Path) -> list[dict]:
    docs = []
    for path in sorted(folder.glob("*-seed*.json")):
        docs.append(json.loads(path.read_text()))
    return docs


def _t975(dof: int) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_sd(values: list[float]) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    m = statistics.fmean(values)
    if len(values) < 2:
        return f"{m:.1f}"
    return f"{m:.1f} ± {statistics.stdev(values):.1f}"


def paired(base: dict[int, float], other: dict[int, float]) -> str:
    """Mean paired difference ``other - base`` over the common seeds, 95 % t interval."""
    seeds = sorted(set(base) & set(other))
    diffs = [other[s] - base[s] for s in seeds if other[s] is not None and base[s] is not None]
    if not diffs:
        return "-"
    m = statistics.fmean(diffs)
    if len(diffs) < 2:
        return f"{m:+.1f} (n=1)"
    half = _t975(len(diffs) - 1) * statistics.stdev(diffs) / math.sqrt(len(diffs))
    return f"{m:+.1f} [{m - half:+.1f}, {m + half:+.1f}]"


def _metric(doc: dict, test: str, metric: str, cls: str | None = None) -> float | None:
    scores = doc["tests"].get(test)
    if scores is None:
        return None
    block = scores["overall"] if cls is None else scores["per_class"].get(cls)
    if block is None:
        return None
    value = block.get(metric)
    return None if value is None else float(value)


def report(docs: list[dict], arms: list[str], baseline: str = BASELINE) -> str:
    if not docs:
        return "no scored runs yet"
    by_arm: dict[str, dict[int, dict]] = {}
    for d in docs:
        by_arm.setdefault(d["arm"], {})[d["seed"]] = d
    arms = [a for a in arms if a in by_arm]
    known = [t.name for t in STANDARD_TESTS]
    tests = sorted(
        dict.fromkeys(t for d in docs for t in d["tests"]),
        key=lambda t: known.index(t) if t in known else len(known),
    )
    commits = sorted({(d["commit"][:10] + ("+dirty" if d.get("dirty") else "")) for d in docs})
    machines = sorted({f"{d['machine']} ({d['precision']})" for d in docs})
    minutes = [d["fit_minutes"] for d in docs if not d.get("resumed")]
    lines = [
        f"# commit(s): {', '.join(commits)}; schedule(s): "
        f"{', '.join(sorted({d['schedule'] for d in docs}))}",
        f"# machine(s): {'; '.join(machines)}",
        f"# fit wall time per run: {statistics.fmean(minutes):.1f} min (mean of "
        f"{len(minutes)} uninterrupted)"
        if minutes
        else "# fit wall time: (resumed runs only)",
    ]
    lines += _summary(by_arm, arms, tests, baseline)
    for test in tests:
        described = next(d["tests"][test]["set"] for d in docs if test in d["tests"])
        lines += _arm_tables(
            by_arm, arms, test, METRICS, f"{test} ({described})", test, baseline=baseline
        )
        both = f"{test}, detection vs association"
        lines += _arm_tables(by_arm, arms, test, DIAGNOSTICS, both, both, baseline=baseline)
        if any(SMALL_CLASS in d["tests"].get(test, {}).get("per_class", {}) for d in docs):
            small = f"{test}, small objects ({SMALL_CLASS})"
            lines += _arm_tables(
                by_arm, arms, test, METRICS, small, small, cls=SMALL_CLASS, baseline=baseline
            )
        classes = list(
            dict.fromkeys(
                c for d in docs if test in d["tests"] for c in d["tests"][test]["per_class"]
            )
        )
        rows = []
        for arm in arms:
            cells = [arm]
            for c in classes:
                idf1 = [_metric(d, test, "IDF1", c) for d in by_arm[arm].values()]
                mota = [_metric(d, test, "MOTA", c) for d in by_arm[arm].values()]
                cells.append(f"{_mean(idf1)} / {_mean(mota)}")
            rows.append(cells)
        if classes:
            lines.append(
                table(["arm", *classes], rows, f"## {test}: per class IDF1 / MOTA (means)")
            )
    return "\n".join(lines)


def _summary(by_arm, arms, tests, baseline: str) -> list[str]:
    """The report's opening: per headline metric, one table of every arm's paired difference
    to ``baseline`` on every test set (rows arms, columns sets), the tables the per-set
    sections below repeat one set at a time."""
    if baseline not in by_arm:
        return []
    base = by_arm[baseline]
    others = [a for a in arms if a != baseline]
    out = []
    for m in ("MOTA", "IDF1", "HOTA"):
        rows = []
        for arm in others:
            runs = by_arm[arm]
            cells = [arm, len(set(runs) & set(base))]
            for test in tests:
                cells.append(
                    paired(
                        {s: _metric(d, test, m) for s, d in base.items()},
                        {s: _metric(d, test, m) for s, d in runs.items()},
                    )
                )
            rows.append(cells)
        if rows:
            out.append(
                table(
                    ["arm", "seeds", *tests],
                    rows,
                    f"## Every set: Δ{m} to {baseline} (mean [95 % CI], seeds paired)",
                )
            )
    return out


def _arm_tables(
    by_arm,
    arms,
    test: str,
    metrics,
    title: str,
    paired_title: str,
    cls: str | None = None,
    baseline: str = BASELINE,
) -> list[str]:
    """Mean ± sd of ``metrics`` per arm (``## <title>: mean ± sd``), then each arm's paired
    difference to ``baseline`` (``## <paired_title>: paired difference to ...``); of class
    ``cls`` only when given."""
    rows = []
    for arm in arms:
        runs = by_arm[arm]
        scored = sum(test in d["tests"] for d in runs.values())  # seeds scored on this set
        rows.append(
            [arm, scored]
            + [mean_sd([_metric(d, test, m, cls) for d in runs.values()]) for m in metrics]
        )
    out = [table(["arm", "seeds", *metrics], rows, f"## {title}: mean ± sd")]
    if baseline not in by_arm:
        return out
    rows = []
    for arm in arms:
        if arm == baseline:
            continue
        rows.append(
            [arm]
            + [
                paired(
                    {s: _metric(d, test, m, cls) for s, d in by_arm[baseline].items()},
                    {s: _metric(d, test, m, cls) for s, d in by_arm[arm].items()},
                )
                for m in metrics
            ]
        )
    if rows:
        out.append(
            table(
                ["arm", *(f"Δ{m}" for m in metrics)],
                rows,
                f"## {paired_title}: paired difference to {baseline} (mean [95 % CI], seeds "
                "paired)",
            )
        )
    return out


def _mean(values: list[float | None]) -> str:
    values = [v for v in values if v is not None]
    return f"{statistics.fmean(values):.1f}" if values else "-"


def _names(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in ARMS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown arm(s) {', '.join(unknown) or text!r}; choose from {', '.join(ARMS)}"
        )
    return names


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seeds(text: str) -> list[int]:
    try:
        seeds = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers like 1,2,3, got {text!r}") from None
    if not seeds or any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"expected non-negative seeds, got {text!r}")
    return seeds


def add_study_options(p: argparse.ArgumentParser, results_help: str) -> None:
    """--seeds, --schedule, --runs and --results: the options the study and its probe share."""
    p.add_argument("--seeds", type=_seeds, default=[1, 2, 3], help="training seeds (1,2,3)")
    p.add_argument("--schedule", choices=SCHEDULES, default="main", help="training length (main)")
    p.add_argument(
        "--runs",
        type=Path,
        default=Path("runs/ablation"),
        help="fit run folders and the test sets (runs/ablation)",
    )
    p.add_argument(
        "--results",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "ablation",
        help=results_help,
    )


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Arms: " + ", ".join(f"{a} ({r})" for a, r in ARMS.items()) + ". Schedules: "
        "main (the synthetic recipe's 12 epochs, fp32), tiny (the test suite's smoke setting).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--arms",
        type=_names,
        default=None,
        help="comma-separated (the four Table II arms; the report: every scored arm)",
    )
    add_study_options(
        p,
        "where the per-run score JSONs go, one folder per schedule (benchmarks/results/ablation)",
    )
    p.add_argument(
        "--jobs",
        type=_positive,
        default=1,
        help="runs at a time, each on cpus / jobs threads and with its own log beside its run "
        "folder (1; on a 2-core host, 2 gave 1.3x the throughput of 1)",
    )
    p.add_argument("--report", action="store_true", help="only print the table of scored runs")
    p.add_argument(
        "--baseline",
        choices=list(ARMS),
        default=BASELINE,
        help=f"the arm the report pairs the others with, seed for seed ({BASELINE}; fairmot-b4 "
        "for the batch regime, fairmot-tr for the transient-trained arms)",
    )
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    # a SIGTERM ends the running stcmot step too (subprocess.run kills its child on SystemExit)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    schedule = SCHEDULES[args.schedule]
    if not args.report:
        if args.arms is None:
            args.arms = list(TABLE_II)
        try:
            run_study(args, schedule)
        except StudyError as exc:  # the other runs finished and were scored; rerun to retry
            print(f"ablation.py: error: {exc}", file=sys.stderr)
            return 1
    arms = args.arms or list(ARMS)
    docs = [d for d in load_scores(args.results / args.schedule) if d["arm"] in arms]
    print(conditions())
    print(report(docs, arms, args.baseline))
    return 0


if __name__ == "__main__":
    sys.exit(main())
