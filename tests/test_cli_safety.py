"""The data-safety contract of docs/cli.md: every mistake is one line and exit code 2 with the file system left as
it was; an existing output is replaced only with --overwrite, resumed only with the same options; an interrupt
says how far the job got and how to go on; files are as readable as the umask allows."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import pytest

from agninav.atomic import atomic_write_bytes
from agninav.cli import main
from agninav.evaluate.benchmark import BenchmarkConfig
from agninav.output import claim_output_dir
from agninav.sim.synth import SynthConfig


def listing(root: Path) -> list[tuple]:
    """Every path under ``root`` with its mode, size and modification time."""
    return sorted(
        (str(p.relative_to(root)), p.stat().st_mode, p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")
    )


def record(folder: Path, command: str, config) -> Path:
    """A folder as an interrupted job of ``command`` leaves it: its job record (and nothing else yet)."""
    job = {k: v for k, v in asdict(config).items() if k not in ("out", "resume", "overwrite", "workers")}
    claim_output_dir(folder, command, job)
    return folder


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("world")
    data = root / "data"
    assert main(["sample", "--out", str(data), "--robots", "dmr1"]) == 0
    labels = data / "labels.npz"
    assert main(["labels", str(data), "--h-max", "0.4", "--out", str(labels), "-q"]) == 0
    (root / "file.txt").write_text("not a folder\n")
    (root / "bad.zip").write_bytes(b"PK\x03\x04 this is not a policy")
    from agninav.perception.train import TrainArgs as PerceptionArgs
    from agninav.planner.train import PolicyTrainArgs as PlannerArgs

    synth = SynthConfig(out="", scenes=2, frames_per_scene=1, width=48, height=36)
    record(root / "synth", "synth", synth)
    record(root / "train", "train", PerceptionArgs(data=str(data), out=""))
    record(root / "planner", "planner train", PlannerArgs(out=""))
    bench = BenchmarkConfig(out="", robots=("dmr1",), methods=("gt-depth-colmin",), trials=1)
    record(root / "bench", "benchmark", bench)
    names = {"data": data, "labels": labels, "file": root / "file.txt", "badzip": root / "bad.zip"}
    names |= {n: root / n for n in ("synth", "train", "planner", "bench")}
    return {"root": str(root), "new": str(root / "new"), **{k: str(v) for k, v in names.items()}}


BENCH = ["--robots", "dmr1", "--methods", "gt-depth-colmin", "--trials", "1"]
SYNTH = ["--scenes", "2", "--frames-per-scene", "1", "--width", "48", "--height", "36"]
MISTAKES = [
    # (argv with {placeholders}, what the one line must say)
    (["sample", "--out", "{data}"], "--overwrite"),
    (["sample", "--out", "{file}"], "is a file"),
    (["sample", "--out", "{new}", "--robots", "{file}"], "file.txt"),
    (["synth", "--out", "{data}", *SYNTH], "exists"),
    (["synth", "--out", "{new}", "--resume", *SYNTH], "nothing to resume"),
    (["synth", "--out", "{synth}", "--resume", *SYNTH[:-4], "--width", "64", "--height", "36"], "width = 48"),
    (["synth", "--out", "{synth}", *SYNTH], "--resume to continue"),
    (["synth", "--out", "{synth}", "--resume", "--overwrite", *SYNTH], "exclude each other"),
    (["labels", "{data}", "--h-max", "0.4", "--out", "{labels}"], "exists"),
    (["labels", "{data}", "--h-max", "0.4", "--out", "{data}"], "would replace or write into the input"),
    (["labels", "{data}", "--h-max", "0.4", "--out", "{synth}"], "is a folder"),
    (["labels", "{data}", "--rule", "centerrow", "--h-max", "0.3"], "the center-row baseline has no height"),
    (["labels", "{data}", "--rule", "centre"], "invalid choice: 'centre'"),
    (["train", "--data", "{root}/missing", "--out", "{new}"], "missing"),
    (["train", "--data", "{data}", "--out", "{file}", "--resume"], "is a file"),
    (["train", "--data", "{data}", "--out", "{new}", "--resume"], "nothing to resume"),
    (["train", "--data", "{data}", "--out", "{train}", "--resume", "--epochs", "3"], "epochs = 10"),
    (["train", "--data", "{data}", "--out", "{train}", "--resume", "--preset", "tiny"], "preset"),
    (["planner", "train", "--out", "{new}", "--steps", "-5"], "steps = -5"),
    (["planner", "train", "--out", "{new}", "--resume"], "nothing to resume"),
    (["planner", "train", "--out", "{planner}", "--resume", "--seed", "3"], "seed = 0"),
    (["planner", "train", "--out", "{planner}"], "--overwrite"),
    (["planner", "evaluate", "--fov-deg", "-10", "--out", "{new}"], "fov_deg = -10"),
    (["planner", "evaluate", "--per-cell", "0", "--out", "{new}"], "--per-cell 0"),
    (["planner", "evaluate", "--doorway-share", "2", "--out", "{new}"], "doorway_share = 2"),
    (["planner", "evaluate", "--policy", "{badzip}", "--out", "{new}"], "not a readable DRL-DCLP policy"),
    (["planner", "evaluate", "--out", "{data}"], "exists"),
    (["evaluate", "perception", "--model", "default", "--data", "{data}", "--h-max", "0.3,x"], "--h-max"),
    (["benchmark", "--out", "{bench}", *BENCH], "--resume to continue"),
    (["benchmark", "--out", "{bench}", "--resume", "--seed", "1", *BENCH], "seed = 0"),
    (["benchmark", "--out", "{new}", "--resume", *BENCH], "nothing to resume"),
    (["benchmark", "--out", "{file}", *BENCH], "is a file"),
    (["ros", "bag", "{data}", "--out", "{data}", "--image-topic", "/camera"], "input"),
    (["import", "folder", "{root}/missing", "--calibration", "{file}", "--out", "{new}"], "no such recording"),
    (["export", "--model", "{train}", "--out", "{file}"], "exists"),
    (["compare", "{bench}", "{bench}", "--out", "{file}"], "exists"),
    (["robot", "from-urdf", "{file}", "--out", "{file}"], "input"),
]


@pytest.mark.parametrize(("argv", "needle"), MISTAKES, ids=[" ".join(a[:2]) + f" [{n}]" for a, n in MISTAKES])
def test_a_mistake_is_one_line_exit_2_and_changes_nothing(world, capsys, argv, needle):
    before = listing(Path(world["root"]))
    try:
        code = main([a.format(**world) for a in argv])
    except SystemExit as exit_:  # argparse's usage errors
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith(("WARNING", "INFO"))]
    assert len(lines) == 1 and needle in lines[0], err
    assert "Traceback" not in err
    assert listing(Path(world["root"])) == before


def test_an_existing_output_is_replaced_only_with_overwrite_and_then_holds_nothing_old(tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["sample", "--out", str(out), "--robots", "dmr1"]) == 0
    (out / "stale.txt").write_text("from an earlier run")
    assert main(["sample", "--out", str(out), "--robots", "dmr2"]) == 2
    assert (out / "frames" / "dmr1.json").is_file()
    assert main(["sample", "--out", str(out), "--robots", "dmr2", "--overwrite"]) == 0
    assert sorted(p.name for p in (out / "frames").iterdir()) == ["dmr2.json"]
    assert not (out / "stale.txt").exists()
    labels = out / "labels.npz"
    assert main(["labels", str(out), "--h-max", "0.4", "--out", str(labels), "-q"]) == 0
    assert main(["labels", str(out), "--h-max", "0.5", "--out", str(labels), "-q"]) == 2
    assert main(["labels", str(out), "--h-max", "0.5", "--out", str(labels), "-q", "--overwrite"]) == 0
    assert "exists; give --overwrite" in capsys.readouterr().err


def test_a_profile_file_names_its_sample_frame(tmp_path, capsys):
    profile = tmp_path / "my robot.yaml"
    assert main(["robots", "--show", "dmr3"]) == 0
    profile.write_text(capsys.readouterr().out.replace("name: dmr3", "name: my robot"))
    assert main(["sample", "--out", str(tmp_path / "data"), "--robots", f"{profile},dmr1"]) == 0
    assert sorted(p.name for p in (tmp_path / "data" / "frames").iterdir()) == ["dmr1.json", "my_robot.json"]


def test_labels_skips_an_unreadable_frame_and_counts_it_and_strict_stops_leaving_no_pictures(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["sample", "--out", str(data), "--robots", "dmr1,dmr2"]) == 0
    (data / "depth" / "dmr2.png").write_bytes(b"not a png")
    out = tmp_path / "labels.npz"
    assert main(["labels", str(data), "--h-max", "0.4", "--out", str(out), "--plot", "-q"]) == 0
    printed = capsys.readouterr().out
    assert "(1 frames)" in printed and "skipped 1 frames: DatasetError" in printed
    assert sorted(p.name for p in (tmp_path / "labels_plots").iterdir()) == ["dmr1.png"]
    strict = tmp_path / "strict.npz"
    assert main(["labels", str(data), "--h-max", "0.4", "--out", str(strict), "--plot", "--strict", "-q"]) == 2
    assert "dmr2" in capsys.readouterr().err
    assert not strict.exists() and not (tmp_path / "strict_plots").exists()


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_are_as_readable_as_the_umask_allows(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write_bytes(tmp_path / "a.bin", b"x")
        claim_output_dir(tmp_path / "run", "synth", {"seed": 0})
    finally:
        os.umask(old)
    for path in (tmp_path / "a.bin", tmp_path / "run" / "job.yaml"):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask


INTERRUPTED = [
    (
        ["synth", "--scenes", "40", "--frames-per-scene", "2", "--width", "48", "--height", "36", "--workers", "2"],
        "frames",
        "*/frames/*.json",
    ),
    (["planner", "train", "--steps", "200000", "--n-envs", "2", "--eval-every", "400"], "steps", "*/curriculum.json"),
]


@pytest.mark.parametrize(("argv", "unit", "started"), INTERRUPTED, ids=["synth", "planner train"])
def test_ctrl_c_says_how_far_the_job_got_and_how_to_resume(tmp_path, argv, unit, started):
    out = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "agninav.cli", *argv, "--out", str(out)]
    child = subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    try:
        deadline = time.monotonic() + 240
        while not list(tmp_path.glob(started)) and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert child.poll() is None, "the job ended before it could be interrupted"
        assert list(tmp_path.glob(started)), "the job did not start within 240 s"
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    last = err.strip().splitlines()[-1]
    name = "planner train" if argv[0] == "planner" else argv[0]
    assert last.startswith(f"agninav {name}: interrupted; ") and f" {unit} done; resume with: agninav " in last
    assert last.endswith("--resume") and str(out) in last


def test_a_job_record_says_which_code_made_the_output(tmp_path):
    import yaml

    from agninav import __version__

    assert main(["sample", "--out", str(tmp_path / "data"), "--robots", "dmr1"]) == 0
    record = yaml.safe_load((tmp_path / "data" / "job.yaml").read_text())
    assert record["command"] == "sample" and record["config"] == {"robots": ["dmr1"], "seed": 0}
    assert record["agninav_version"] == __version__
    assert len(record.get("git_commit", "0" * 40).split("+")[0]) == 40  # a checkout records its commit
