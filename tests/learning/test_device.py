"""``--device`` / ``--amp``: resolving names, refusing what the machine lacks, CPU runs unchanged, GPU runs
(``@pytest.mark.cuda``, skipped where torch sees no CUDA GPU) that load and act on the CPU."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import load_checkpoint
from learning.cli.main import main
from learning.data.demos import open_demos
from learning.data.windows import DemoWindows
from learning.device import check_amp, device_name, resolve_device, to_device
from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.registry import ActOptions, get_method
from learning.train.run import level_config
from learning.train.trainer import seed_everything, train
from tests.learning.random_demos import record_random_demos

TASK = "lighter"


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_random_demos(tmp_path_factory.mktemp("demos"), TASK, episodes=2, steps=12)


@pytest.fixture
def no_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine where torch sees no CUDA GPU, whatever this one has."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


def _train_cli(demos: Path, out: Path, level: str = "low", *extra: str) -> list[str]:
    return ["train", level, "--task", TASK, "--demos", str(demos), "--out", str(out), "--steps", "4",
            "--batch-size", "2", "--threads", "1", "--json", *extra]


def test_resolve_device_names(no_gpu: None) -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cpu")  # no GPU: auto is the CPU
    for name in ("cuda", "cuda:0", "cuda:3"):
        with pytest.raises(DexcraftError, match=f"--device {name}: torch sees no CUDA GPU"):
            resolve_device(name)
    with pytest.raises(DexcraftError, match="must be auto, cpu, cuda or cuda:N"):
        resolve_device("gpu")


def test_resolve_device_checks_the_gpu_index(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(DexcraftError, match=r"sees 2 CUDA GPU\(s\), cuda:0..cuda:1"):
        resolve_device("cuda:2")


@pytest.mark.parametrize("bad", ["gpu", "cuda:", "cuda:x", "CPU", "cuda0", "mps"])
def test_device_flag_spelling(bad: str) -> None:
    assert device_name("cuda:7") == "cuda:7"
    with pytest.raises(argparse.ArgumentTypeError, match="must be auto, cpu, cuda or cuda:N"):
        device_name(bad)


def test_fp16_runs_on_cuda_only() -> None:
    for amp in ("off", "bf16"):
        check_amp(amp, torch.device("cpu"))
    check_amp("fp16", torch.device("cuda", 0))  # checked without touching a GPU
    with pytest.raises(DexcraftError, match="--amp fp16 runs on CUDA only"):
        check_amp("fp16", torch.device("cpu"))
    with pytest.raises(DexcraftError, match="must be one of off, bf16, fp16"):
        check_amp("fp8", torch.device("cpu"))


def test_cpu_batches_stay_the_same_objects() -> None:
    batch = (torch.zeros(2), {"a": torch.ones(1)})
    assert to_device(batch, torch.device("cpu")) is batch


@pytest.mark.parametrize("argv", [
    ["train", "low", "--device", "cuda"], ["train", "high", "--device", "cuda:1"],
    ["train", "low", "--device", "cpu", "--amp", "fp16"], ["train", "high", "--amp", "fp16"],
    ["pretrain", "--device", "cuda"], ["pretrain", "--device", "cpu", "--amp", "fp16"],
    ["eval", "--device", "cuda"], ["eval-pretrain", "--device", "cuda"],
    ["bench", "policy", "--device", "cuda"], ["bench", "train", "--device", "cuda"],
    ["bench", "train", "--amp", "fp16"], ["train", "low", "--device", "gpu"],
])
def test_the_cli_refuses_a_missing_gpu_with_one_line(argv: list[str], no_gpu: None, demos: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Exit 2 and one line naming the flag, before any work (no run folder is written)."""
    paths = {"train": ["--task", TASK, "--demos", str(demos), "--out", str(tmp_path / "run")],
             "pretrain": ["--data", str(demos), "--out", str(tmp_path / "run")],
             "eval": ["--run", str(tmp_path / "run"), "--task", TASK],
             "eval-pretrain": ["--run", str(tmp_path / "run"), "--data", str(demos)], "bench": []}
    assert main([*argv, *paths[argv[0]]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    flag = "--amp" if "--amp" in argv else "--device"
    assert len(err) == 1 and err[0].startswith("dexcraft: error:") and flag in err[0]
    assert not (tmp_path / "run").exists()


def test_every_device_flag_says_what_auto_means(capsys: pytest.CaptureFixture[str]) -> None:
    for command in (["train"], ["pretrain"], ["eval"], ["eval-pretrain"], ["bench", "policy"], ["bench", "train"]):
        with pytest.raises(SystemExit):
            main([*command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "auto is cuda when torch sees a CUDA GPU, else cpu" in text, command
        assert ("--amp" in text) == (command[0] in ("train", "pretrain") or command == ["bench", "train"]), command


def test_device_cpu_trains_what_no_flag_trains(demos: Path, tmp_path: Path, no_gpu: None) -> None:
    """A CPU run is the same run with or without --device: same loss curve, same weights."""
    for level in ("low", "high"):
        assert main(_train_cli(demos, tmp_path / f"auto_{level}", level)) == 0
        assert main(_train_cli(demos, tmp_path / f"cpu_{level}", level, "--device", "cpu")) == 0
        auto, cpu = tmp_path / f"auto_{level}", tmp_path / f"cpu_{level}"
        assert (auto / "loss.csv").read_text() == (cpu / "loss.csv").read_text()
        a, c = load_checkpoint(auto / "checkpoints" / "last.pt"), load_checkpoint(cpu / "checkpoints" / "last.pt")
        assert a["model"].keys() == c["model"].keys()
        assert all(torch.equal(a["model"][k], c["model"][k]) for k in a["model"])


def test_bf16_on_the_cpu_trains_and_the_run_acts_in_float32(demos: Path, tmp_path: Path) -> None:
    """``--amp bf16`` on the CPU: the loss under autocast, float32 weights saved, the policy acts in float32."""
    for level in ("low", "high"):
        assert main(_train_cli(demos, tmp_path / level, level, "--device", "cpu", "--amp", "bf16")) == 0
        weights = load_checkpoint(tmp_path / level / "checkpoints" / "last.pt")["model"]
        assert all(w.dtype == torch.float32 for w in weights.values() if w.is_floating_point())
        assert all(v == v for v in _losses(tmp_path / level))  # finite rows (NaN would have stopped the run)
    plain = tmp_path / "plain"
    assert main(_train_cli(demos, plain, "low", "--device", "cpu")) == 0
    assert _losses(plain) != _losses(tmp_path / "low")  # autocast really ran (bf16 rounds the loss differently)
    low = GoalDiffusionPolicy.from_run(tmp_path / "low", task=TASK)
    batch = DemoWindows(DemoDataset(demos), batch_size=2).sample()
    chunk = low.predict_chunk(batch["obs"], batch["goal_hand_kp"], generator=torch.Generator().manual_seed(0))
    assert chunk.dtype == torch.float32 and chunk.isfinite().all()


@pytest.mark.parametrize("level", ["low", "high"])
def test_bf16_keeps_the_loss_curve_200_steps_in(level: str, demos: Path, tmp_path: Path) -> None:
    """Same seed, same data: bf16 autocast's loss after 200 steps (mean of the last 5 logged) within 2% of float32's
    (the same batches and noise are drawn, so only the precision differs)."""
    def mean_tail(run: Path) -> float:
        tail = _losses(run)[-5:]
        return sum(tail) / len(tail)

    runs = {}
    for amp in ("off", "bf16"):
        runs[amp] = tmp_path / amp
        argv = [a if a != "4" else "200" for a in _train_cli(demos, runs[amp], level, "--amp", amp)]
        assert main([*argv, "--batch-size", "8"]) == 0
    fp32, bf16 = mean_tail(runs["off"]), mean_tail(runs["bf16"])
    assert abs(bf16 - fp32) <= 0.02 * abs(fp32), (fp32, bf16)


def test_a_cpu_checkpoint_loads_on_the_cpu_and_acts(demos: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    for level in ("low", "high"):
        assert main(_train_cli(demos, run / level, level, "--device", "cpu")) == 0
    low = GoalDiffusionPolicy.from_run(run / "low", task=TASK, device="cpu")
    batch = DemoWindows(DemoDataset(demos), batch_size=2).sample()
    chunk = low.predict_chunk(batch["obs"], batch["goal_hand_kp"], generator=torch.Generator().manual_seed(0))
    assert low.device == torch.device("cpu") and chunk.shape == (2, 4, 22) and chunk.isfinite().all()
    capsys.readouterr()
    assert main(["eval", "--run", str(run), "--task", TASK, "--episodes", "1", "--max-steps", "5", "--videos", "0",
                 "--device", "cpu", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["n_episodes"] == 1


@pytest.mark.parametrize("method", ["hp_scratch", "dp3"])
def test_the_factories_load_onto_the_options_device(method: str, demos: Path, tmp_path: Path) -> None:
    """``ActOptions.device`` reaches every level's loading (the "meta" device stands in for a GPU here)."""
    spec = get_method(method)
    for level in spec.levels:
        assert main(["train", level, "--method", method, "--task", TASK, "--demos", str(demos), "--out",
                     str(tmp_path / level), "--steps", "1", "--batch-size", "2", "--device", "cpu", "--json"]) == 0
    policy = spec.actor(str(tmp_path), TASK, ActOptions(device="meta"))(None)
    levels = [policy.low] + ([policy.high] if policy.high is not None else [])
    assert len(levels) == len(spec.levels)
    assert all(p.device.type == "meta" for level in levels for p in level.parameters())


# ---------------------------------------------------------------- CUDA (skipped where torch sees no GPU)


@pytest.fixture
def exact_cuda():
    """No TF32 in cuDNN convolutions for the comparisons (matmuls already default to full float32)."""
    previous = torch.backends.cudnn.allow_tf32
    torch.backends.cudnn.allow_tf32 = False
    yield torch.device("cuda", 0)
    torch.backends.cudnn.allow_tf32 = previous


def _train_low(demos: Path, out: Path, device: str | torch.device, steps: int = 5, amp: str = "off",
               stop_after: int | None = None) -> dict:
    """The low level trained for ``steps`` with a loss row every step (``train_level`` logs every 10th)."""
    dataset = open_demos(demos, TASK, required_keys=GoalDiffusionPolicy.required_keys)
    seed_everything(0)
    config = level_config(GoalDiffusionPolicy, "laptop")
    training = dataclasses.replace(config.training.for_run(steps, 4, 0), log_every=1)
    sampler = GoalDiffusionPolicy.make_sampler(dataset, config, training.batch_size)
    policy = GoalDiffusionPolicy(config)
    policy.prepare(sampler)
    meta = {"kind": "low", "task": TASK, "policy_config": config.to_dict()}
    return train(policy, sampler.sample, training, out, run_meta=meta, progress=False, device=device, amp=amp,
                 stop_after=stop_after)


def _losses(run: Path) -> list[float]:
    return [float(row.split(",")[1]) for row in (run / "loss.csv").read_text().strip().splitlines()[1:]]


@pytest.mark.cuda
def test_cuda_training_follows_the_cpu_run_and_acts_on_the_cpu(demos: Path, tmp_path: Path, exact_cuda) -> None:
    _train_low(demos, tmp_path / "cpu", "cpu")
    _train_low(demos, tmp_path / "cuda", exact_cuda)
    cpu, cuda = _losses(tmp_path / "cpu"), _losses(tmp_path / "cuda")
    assert len(cpu) == len(cuda) == 5
    # the same batches, augmentations and noise (all from the CPU generator): only float rounding differs
    assert cuda == pytest.approx(cpu, rel=1e-2, abs=1e-4)
    weights = load_checkpoint(tmp_path / "cuda" / "checkpoints" / "last.pt")["model"]
    assert all(w.device.type == "cpu" for w in weights.values())  # saved weights load anywhere
    batch = DemoWindows(DemoDataset(demos), batch_size=2).sample()
    chunks = {}
    for name, device in (("cpu", "cpu"), ("cuda", exact_cuda)):
        policy = GoalDiffusionPolicy.from_run(tmp_path / "cuda", task=TASK, device=device)
        assert policy.device.type == name
        chunks[name] = policy.predict_chunk(batch["obs"], batch["goal_hand_kp"],
                                            generator=torch.Generator().manual_seed(0))
    assert chunks["cuda"].device.type == "cpu" and chunks["cpu"].shape == (2, 4, 22)
    torch.testing.assert_close(chunks["cuda"], chunks["cpu"], rtol=1e-3, atol=2e-3)


@pytest.mark.cuda
def test_cuda_run_resumes_on_the_cpu(demos: Path, tmp_path: Path, exact_cuda) -> None:
    """A run stopped on the GPU resumes on the CPU (weights and optimizer state load from CPU tensors)."""
    assert not _train_low(demos, tmp_path / "mixed", exact_cuda, stop_after=3)["done"]
    assert _train_low(demos, tmp_path / "mixed", "cpu")["done"]
    _train_low(demos, tmp_path / "cpu", "cpu")
    assert _losses(tmp_path / "mixed") == pytest.approx(_losses(tmp_path / "cpu"), rel=1e-2, abs=1e-4)


@pytest.mark.cuda
def test_cuda_high_level_and_mixed_precision(demos: Path, tmp_path: Path) -> None:
    for amp in ("off", "bf16", "fp16"):
        run = tmp_path / f"high_{amp}"
        assert main(_train_cli(demos, run, "high", "--device", "cuda", "--amp", amp)) == 0
        state = load_checkpoint(run / "checkpoints" / "last.pt")
        assert ("grad_scaler" in state) == (amp == "fp16")
        policy = SubgoalPolicy.from_run(run, task=TASK, device="cpu")
        td = DemoDataset(demos).trajectory(0)[:2]
        goal = policy.predict(td["pointcloud"], td["point_labels"], td["hand_kp"],
                              generator=torch.Generator().manual_seed(0))
        assert goal.shape == (2, 16, 3) and goal.isfinite().all()
    assert main(_train_cli(demos, tmp_path / "low_fp16", "low", "--device", "cuda", "--amp", "fp16")) == 0


@pytest.mark.cuda
def test_cuda_bench(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "train", "--device", "cuda", "--batch-size", "4", "--high-batch-size", "2",
                 "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["device"].startswith("cuda") and figures["low_samples_per_s"] > 0
    assert main(["bench", "policy", "--device", "cuda", "--repeats", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["chunk_ms"] > 0
