"""The training loop, run directories, checkpoints, --resume, augmentations and prediction."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from marslgpr_data import SequenceDataset
from marslgpr_data.baselines.gprformer import GPRFormerConfig
from marslgpr_data.baselines.inference import dataset_for, load_model, predict
from marslgpr_data.baselines.runs import open_run
from marslgpr_data.baselines.training import augment, epoch_seed, lr_factor, resolve_device, train, window_target
from marslgpr_data.checksums import sha256
from marslgpr_data.cli import main
from marslgpr_data.errors import ConfigError, DataError, ParameterError, UsageError
from marslgpr_data.h5 import open_sequence
from marslgpr_data.metrics import window_truth

TINY = GPRFormerConfig(
    width=16, layers=1, heads=1, mlp_ratio=2.0, head_hidden=8, batch_size=32, epochs=3, val_sequences=1, dropout=0.1
)
"""A GPRFormer small enough to train in a second, with dropout on (so the RNG matters)."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def weights(run_dir: Path) -> dict[str, torch.Tensor]:
    return load_model(open_run(run_dir)).state_dict()


def assert_same_weights(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for name in a:
        assert torch.equal(a[name], b[name]), name


class Stop(KeyboardInterrupt):
    """What Ctrl-C raises, at a chosen moment."""


# --- the loop


def test_a_tiny_run_lowers_the_loss_and_writes_a_self_describing_run(h5_world: Path, tmp_path: Path) -> None:
    config = dataclasses.replace(TINY, epochs=6, learning_rate=3e-3)
    run = train(h5_world, tmp_path / "run", "gprformer", config, device="cpu")
    losses = [r.train_loss for r in run.history]
    assert [r.epoch for r in run.history] == [1, 2, 3, 4, 5, 6]
    assert losses[-1] < 0.5 * losses[0]
    assert all(r.val_loss is not None and r.val_loss > 0 for r in run.history)
    assert run.history[-1].learning_rate == pytest.approx(3e-3 * 0.01)  # the linear schedule's end

    record = json.loads((tmp_path / "run" / "run.json").read_text())
    assert record["model"] == "gprformer" and record["seed"] == 0 and record["config"]["samples"] == 200
    assert record["threads"] == torch.get_num_threads() == 1
    assert GPRFormerConfig.from_dict(record["config"]) == dataclasses.replace(config, samples=200)
    files = record["data"]["files"]
    assert sorted(f["role"] for f in files) == ["train", "train", "val"]  # three train sequences, one held out
    for f in files:
        assert f["sha256"] == sha256(Path(f["file"]))
    history = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert history[0].startswith("epoch,train_loss,val_loss,learning_rate") and len(history) == 7
    assert open_run(tmp_path / "run").finished_epochs() == [5, 6]  # the last two checkpoints kept


def test_the_same_seed_gives_the_same_weights_and_another_seed_others(h5_world: Path, tmp_path: Path) -> None:
    config = dataclasses.replace(TINY, epochs=1)
    train(h5_world, tmp_path / "a", "gprformer", config, device="cpu")
    train(h5_world, tmp_path / "b", "gprformer", config, device="cpu")
    train(h5_world, tmp_path / "c", "gprformer", dataclasses.replace(config, seed=1), device="cpu")
    assert_same_weights(weights(tmp_path / "a"), weights(tmp_path / "b"))
    other = weights(tmp_path / "c")
    assert not all(torch.equal(other[k], v) for k, v in weights(tmp_path / "a").items())


def test_a_checkpoint_round_trips_bit_exactly(h5_world: Path, tmp_path: Path) -> None:
    run = train(h5_world, tmp_path / "run", "gprformer", dataclasses.replace(TINY, epochs=1), device="cpu")
    net = run.kind.build(run.config)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    net(torch.randn(4, 10, 200)).square().mean().backward()
    optimizer.step()  # an optimizer state with tensors in it
    saved = {"model_state": net.state_dict(), "optimizer": optimizer.state_dict(), "schedule": {}, "history": []}
    run.save_checkpoint(7, saved, keep=None)
    loaded = open_run(tmp_path / "run").load_checkpoint(7)
    assert_same_weights(loaded["model_state"], net.state_dict())
    for key, moments in optimizer.state_dict()["state"].items():
        for name, value in moments.items():
            assert torch.equal(loaded["optimizer"]["state"][key][name], value), (key, name)
    assert loaded["config"] == run.config.to_dict() and loaded["epoch"] == 7
    assert_same_weights(load_model(open_run(tmp_path / "run"), epoch=7).state_dict(), net.state_dict())


def stopped_after_two_epochs(h5_world: Path, out: Path) -> None:
    """Train TINY into ``out`` and stop it, as Ctrl-C would, after its second epoch."""

    def stop_after_two(record: object) -> None:
        if record.epoch == 2:  # type: ignore[attr-defined]
            raise Stop

    with pytest.raises(Stop):
        train(h5_world, out, "gprformer", TINY, device="cpu", on_epoch=stop_after_two)


def test_resume_after_ctrl_c_gives_the_weights_of_an_uninterrupted_run(h5_world: Path, tmp_path: Path) -> None:
    train(h5_world, tmp_path / "whole", "gprformer", TINY, device="cpu", keep_checkpoints=None)
    stopped_after_two_epochs(h5_world, tmp_path / "cut")
    assert open_run(tmp_path / "cut").last_epoch() == 2
    run = train(h5_world, tmp_path / "cut", "gprformer", device="cpu", resume=True)
    assert [r.epoch for r in run.history] == [1, 2, 3]
    assert_same_weights(weights(tmp_path / "whole"), weights(tmp_path / "cut"))
    whole = open_run(tmp_path / "whole").history
    assert [r.train_loss for r in run.history] == [r.train_loss for r in whole]


def thread_warnings(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if "CPU thread" in str(w.message)]


def test_resuming_at_another_number_of_threads_warns(h5_world: Path, tmp_path: Path) -> None:
    stopped_after_two_epochs(h5_world, tmp_path / "cut")  # at one thread (the module's fixture)
    torch.set_num_threads(2)
    try:
        with pytest.warns(UserWarning, match=r"started at 1 CPU thread, resumed at 2: .*--threads 1") as caught:
            train(h5_world, tmp_path / "cut", "gprformer", device="cpu", resume=True)
        assert [w.filename for w in caught if "CPU thread" in str(w.message)] == [__file__]  # names the caller
        # a run.json from before the threads were recorded resumes without a word about them
        stopped_after_two_epochs(h5_world, tmp_path / "old")
        record = json.loads((tmp_path / "old" / "run.json").read_text())
        del record["threads"]
        (tmp_path / "old" / "run.json").write_text(json.dumps(record))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            train(h5_world, tmp_path / "old", "gprformer", device="cpu", resume=True)
        assert thread_warnings(caught) == []
    finally:
        torch.set_num_threads(1)


def test_train_resume_on_the_command_line_goes_on_at_the_runs_threads(h5_world: Path, tmp_path: Path) -> None:
    # Even this tiny model ended an epoch with other weights at two threads than at one on the
    # 2-core machine this was written on, so the weights catch a resume at the process's count.
    train(h5_world, tmp_path / "whole", "gprformer", TINY, device="cpu")
    stopped_after_two_epochs(h5_world, tmp_path / "cut")
    stopped_after_two_epochs(h5_world, tmp_path / "told")
    torch.set_num_threads(2)  # the process's default is not what the runs started with
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            argv = ["train", "gprformer", "--data", str(h5_world), "--resume"]
            assert main([*argv, "--out", str(tmp_path / "cut")]) == 0
            assert torch.get_num_threads() == 1
            assert thread_warnings(caught) == []
            assert main([*argv, "--out", str(tmp_path / "told"), "--threads", "2"]) == 0  # as asked, and told
            assert torch.get_num_threads() == 2
            assert thread_warnings(caught) == [
                f"{tmp_path / 'told'}: started at 1 CPU thread, resumed at 2: it will not be bit for bit an "
                "uninterrupted run; resume with `--threads 1` (torch.set_num_threads(1)) for that"
            ]
    finally:
        torch.set_num_threads(1)
    assert_same_weights(weights(tmp_path / "whole"), weights(tmp_path / "cut"))


def test_ctrl_c_in_the_middle_of_an_epoch_keeps_only_finished_epochs(h5_world: Path, tmp_path: Path) -> None:
    def stop_in_epoch_two(p: object) -> None:
        if p.epoch == 2 and p.step == 2:  # type: ignore[attr-defined]
            raise Stop

    with pytest.raises(Stop):
        train(h5_world, tmp_path / "cut", "gprformer", TINY, device="cpu", on_step=stop_in_epoch_two)
    run = open_run(tmp_path / "cut")
    assert run.finished_epochs() == [1] and [r.epoch for r in run.history] == [1]
    assert not [p for p in (tmp_path / "cut" / "checkpoints").iterdir() if p.name.endswith(".partial")]
    train(h5_world, tmp_path / "cut", "gprformer", device="cpu", resume=True)
    train(h5_world, tmp_path / "whole", "gprformer", TINY, device="cpu")
    assert_same_weights(weights(tmp_path / "whole"), weights(tmp_path / "cut"))


def test_what_a_run_refuses(h5_world: Path, tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(UsageError, match="not an empty directory"):
        train(h5_world, tmp_path / "full", "gprformer", TINY, device="cpu")
    with pytest.raises(UsageError, match="not a run directory"):
        train(h5_world, tmp_path / "nothing", "gprformer", device="cpu", resume=True)
    run = dataclasses.replace(TINY, epochs=1)
    train(h5_world, tmp_path / "run", "gprformer", run, device="cpu")
    with pytest.raises(UsageError, match=r"epochs=1 \(not 2\)"):
        train(h5_world, tmp_path / "run", "gprformer", dataclasses.replace(run, epochs=2), device="cpu", resume=True)
    with pytest.raises(UsageError, match="GPRFormer run, not Wick"):
        train(h5_world, tmp_path / "run", "wick", device="cpu", resume=True)
    with pytest.raises(ParameterError, match="model must be one of gprformer, wick"):
        train(h5_world, tmp_path / "x", "resnet", device="cpu")
    with pytest.raises(ParameterError, match="device"):
        resolve_device("tpu")


def test_resume_refuses_other_data(h5_world: Path, tmp_path: Path) -> None:
    import shutil

    import h5py

    data = tmp_path / "h5"
    shutil.copytree(h5_world, data)
    two = dataclasses.replace(TINY, epochs=2)

    def stop(record: object) -> None:
        raise Stop

    with pytest.raises(Stop):
        train(data, tmp_path / "run", "gprformer", two, device="cpu", on_epoch=stop)
    run = open_run(tmp_path / "run")
    val = next(f for f in run.record["data"]["files"] if f["role"] == "val")
    train_file = Path(next(f for f in run.record["data"]["files"] if f["role"] == "train")["file"])
    with h5py.File(train_file, "a") as f:  # converted again, in effect: other bytes
        f.attrs["touched"] = 1
    with pytest.raises(UsageError, match="the data changed since the run started"):
        train(data, tmp_path / "run", "gprformer", device="cpu", resume=True)
    Path(val["file"]).unlink()
    with pytest.raises(UsageError, match="trained on other sequences"):
        train(data, tmp_path / "run", "gprformer", device="cpu", resume=True)


def test_a_damaged_checkpoint_is_named(h5_world: Path, tmp_path: Path) -> None:
    run = train(h5_world, tmp_path / "run", "gprformer", dataclasses.replace(TINY, epochs=1), device="cpu")
    run.checkpoint_path(1).write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match=r"epoch-0001\.pt: not a readable checkpoint"):
        load_model(open_run(tmp_path / "run"))


# --- the pieces


def test_the_target_is_the_displacement_over_the_last_span_steps() -> None:
    steps = torch.tensor([[0.0, 1.0, 2.0, -4.0], [0.0, -1.0, -1.0, -1.0]])
    assert window_target(steps, 3, "signed").tolist() == [-1.0, -3.0]  # a GPRFormer window of 4: 3 steps
    assert window_target(steps, 2, "signed").tolist() == [-2.0, -2.0]  # Wick.*: the last two
    assert window_target(steps, 3, "magnitude").tolist() == [1.0, 3.0]


def test_reversing_a_window_reverses_its_traces_and_negates_its_steps() -> None:
    config = GPRFormerConfig(augment_reverse=1.0, direction="magnitude")
    bscan = torch.arange(2 * 4 * 3, dtype=torch.float32).reshape(2, 4, 3)
    steps = torch.tensor([[0.0, 1.0, 2.0, 4.0], [0.0, 0.5, 0.0, -1.0]])
    flipped, flipped_steps = augment(bscan, steps, config, torch.Generator().manual_seed(0))
    assert torch.equal(flipped, bscan.flip(1))
    assert flipped_steps.tolist() == [[0.0, -4.0, -2.0, -1.0], [0.0, 1.0, -0.0, -0.5]]
    # Over the whole window the displacement is negated; over the last two steps it is minus the first two.
    assert window_target(flipped_steps, 3, "signed").tolist() == [-7.0, 0.5]
    assert window_target(flipped_steps, 2, "signed").tolist() == [-3.0, -0.5]
    again, again_steps = augment(flipped, flipped_steps, config, torch.Generator().manual_seed(0))
    assert torch.equal(again, bscan) and torch.equal(again_steps, steps)


def test_the_other_augmentations_are_off_at_zero_and_do_what_they_say() -> None:
    bscan = torch.randn(64, 10, 200, generator=torch.Generator().manual_seed(1))
    steps = torch.rand(64, 10)
    same, same_steps = augment(bscan, steps, GPRFormerConfig(), torch.Generator().manual_seed(0))
    assert torch.equal(same, bscan) and torch.equal(same_steps, steps)

    noisy, _ = augment(bscan, steps, GPRFormerConfig(augment_noise=0.5), torch.Generator().manual_seed(0))
    ratio = (noisy - bscan).std() / bscan.std()
    assert 0.45 < float(ratio) < 0.55

    gained, _ = augment(bscan, steps, GPRFormerConfig(augment_gain=0.2), torch.Generator().manual_seed(0))
    gain = gained[:, 0, 0] / bscan[:, 0, 0]
    assert torch.allclose(gained, bscan * gain[:, None, None], rtol=1e-4)  # one gain a window
    assert 0.1 < float(gain.log().std()) < 0.3

    shifted, _ = augment(bscan, steps, GPRFormerConfig(augment_shift=3), torch.Generator().manual_seed(0))
    moved = 0
    for window, original in zip(shifted, bscan, strict=True):
        shift = next(s for s in range(-3, 4) if torch.equal(window[:, 10:190], original[:, 10 - s : 190 - s]))
        moved += shift != 0
        if shift > 0:  # shifted later in time: the first samples repeat the first, nothing wraps round
            assert torch.equal(window[:, :shift], original[:, :1].expand(-1, shift))
        elif shift < 0:
            assert torch.equal(window[:, shift:], original[:, -1:].expand(-1, -shift))
    assert moved > 40  # most windows moved; seven shifts to draw from


def test_the_schedule_warms_up_then_decays_linearly() -> None:
    linear = GPRFormerConfig(lr_end_factor=0.1)
    assert [lr_factor(linear, s, 100) for s in (0, 50, 100, 150)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    warm = GPRFormerConfig(lr_warmup_steps=4, lr_schedule="constant")
    assert [lr_factor(warm, s, 100) for s in (0, 1, 3, 4, 99)] == pytest.approx([0.25, 0.5, 1.0, 1.0, 1.0])
    both = GPRFormerConfig(lr_warmup_steps=10, lr_end_factor=0.0)
    # After the warm-up the decay starts from the full rate and ends with the last step.
    assert [lr_factor(both, s, 100) for s in (9, 10, 55, 100)] == pytest.approx([1.0, 1.0, 0.5, 0.0])


def test_epoch_seeds_differ_by_epoch_by_seed_and_by_stream() -> None:
    streams = ("shuffle", "dropout", "augment")
    seeds = {epoch_seed(s, e, k) for s in range(5) for e in range(1, 50) for k in streams}
    assert len(seeds) == 5 * 49 * 3
    assert all(0 <= seed < 1 << 63 for seed in seeds)


def test_a_signed_model_refuses_reversed_windows() -> None:
    with pytest.raises(ParameterError, match="augment_reverse needs direction"):
        GPRFormerConfig(augment_reverse=0.5)


def test_the_gaussian_loss_has_no_floor_under_the_variance() -> None:
    from marslgpr_data.baselines.training import loss_of

    class Fixed(torch.nn.Module):
        def __init__(self, log_var: float) -> None:
            super().__init__()
            self.log_var = torch.nn.Parameter(torch.tensor(log_var))

        def forward(self, bscan: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            return torch.zeros(len(bscan)), self.log_var.expand(len(bscan))

    # An error of 0.3 mm with a predicted standard deviation of 0.05 mm: the loss must push the
    # variance up (d loss / d log_var = (1 - error^2 / variance) / 2 < 0), also below (1 mm)^2.
    model = Fixed(float(np.log(0.05e-3**2)))
    loss = loss_of(model, torch.zeros(4, 1, 1), torch.full((4,), 0.3e-3))
    loss.backward()
    expected = 0.5 * (1 - (0.3e-3) ** 2 / 0.05e-3**2)
    assert float(model.log_var.grad) == pytest.approx(expected, rel=1e-4)


# --- predictions


def test_predictions_cover_each_window_of_each_sequence(h5_world: Path, tmp_path: Path) -> None:
    run = train(h5_world, tmp_path / "run", "gprformer", dataclasses.replace(TINY, epochs=1), device="cpu")
    net = load_model(run)
    ds = dataset_for(net, str(h5_world), "test")
    out = predict(net, ds)
    assert [p.sequence for p in out] == ds.sequences
    for p in out:
        targets = ds.window_targets(p.sequence)
        np.testing.assert_array_equal(p.starts, targets["index"])  # a window of k spans its k - 1 steps
        assert p.span == 9 and p.variance is None
        one = ds[int(ds.windows_of(p.sequence)[3])]
        with torch.inference_mode():
            expected = float(net(one["bscan"][None])[0])
        assert p.prediction[3] == pytest.approx(expected, abs=1e-6)


def test_a_magnitude_model_takes_the_sign_of_the_wheels(h5_world: Path, tmp_path: Path) -> None:
    config = dataclasses.replace(TINY, epochs=1, direction="magnitude")
    run = train(h5_world, tmp_path / "run", "gprformer", config, device="cpu")
    net = load_model(run)
    ds = dataset_for(net, str(h5_world), "test")
    signed = predict(net, ds, direction="signed")
    signed_by_wheels = predict(net, ds)
    for a, b in zip(signed, signed_by_wheels, strict=True):
        np.testing.assert_array_equal(np.abs(b.prediction), np.abs(a.prediction))
        with open_sequence(ds.paths[ds.sequences.index(a.sequence)]) as f:
            truth = window_truth(a.starts, a.span, f.read("aligned/displacement"))
        moving = np.abs(truth) > 0.05  # the sign of a window that hardly moved is a coin toss
        assert (truth[moving] < 0).any() and (truth[moving] > 0).any()  # the test sequence reverses
        assert np.mean(np.sign(b.prediction[moving]) == np.sign(truth[moving])) > 0.95


def test_a_dataset_of_another_window_is_refused(h5_world: Path, tmp_path: Path) -> None:
    run = train(h5_world, tmp_path / "run", "gprformer", dataclasses.replace(TINY, epochs=1), device="cpu")
    with pytest.raises(ParameterError, match="windows of 5 traces; the model reads 10"):
        predict(load_model(run), SequenceDataset(h5_world, window=5))


# --- the command line


def test_train_on_the_command_line(h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "tiny.toml"
    config.write_text("width = 16\nlayers = 1\nheads = 1\nmlp_ratio = 2.0\nhead_hidden = 8\nval_sequences = 1\n")
    out = tmp_path / "run"
    argv = ["train", "gprformer", "--data", str(h5_world), "--out", str(out), "--config", str(config)]
    assert main([*argv, "--epochs", "2", "--seed", "3", "--device", "cpu"]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == str(out)
    assert "epoch 2: training loss" in captured.err
    run = open_run(out)
    assert run.config.seed == 3 and run.config.epochs == 2 and run.config.width == 16
    assert main([*argv, "--epochs", "3", "--resume"]) == 2
    assert "epochs=2 (not 3)" in capsys.readouterr().err
    assert main([*argv, "--threads", "0", "--resume"]) == 2
    assert "--threads must be at least 1, not 0" in capsys.readouterr().err
    assert main(["train", "gprformer", "--data", str(h5_world), "--out", str(out), "--resume"]) == 0
    assert "nothing to do" in capsys.readouterr().err.lower()


@pytest.mark.parametrize(
    ("text", "message"),
    [("layer = 3\n", "unknown GPRFormer config keys layer"), ("layers = [\n", "not a readable TOML table")],
)
def test_a_bad_config_file_is_one_line_naming_it(
    h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    config = tmp_path / "bad.toml"
    config.write_text(text)
    code = main(["train", "gprformer", "--data", str(h5_world), "--out", str(tmp_path / "r"), "--config", str(config)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and err[0].startswith(f"error: {config}: ") and message in err[0]
    assert not (tmp_path / "r").exists()


def test_the_config_file_reader_refuses_what_is_not_a_table(tmp_path: Path) -> None:
    from marslgpr_data.cli.baselines import read_config_file

    path = tmp_path / "c.json"
    path.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="table"):
        read_config_file(path)


def test_ctrl_c_stops_training_promptly_and_keeps_the_finished_epochs(h5_world: Path, tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "tiny.toml"
    config.write_text("width = 16\nlayers = 1\nheads = 1\nmlp_ratio = 2.0\nhead_hidden = 8\nval_sequences = 1\n")
    out = tmp_path / "run"
    argv = ["train", "gprformer", "--data", str(h5_world), "--out", str(out), "--config", str(config)]
    child = subprocess.Popen(
        [sys.executable, "-m", "marslgpr_data", *argv, "--epochs", "1000", "--device", "cpu"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not (out / "checkpoints" / "epoch-0002.pt").exists():
        assert child.poll() is None and time.monotonic() < deadline, child.stderr.read() if child.stderr else ""
        time.sleep(0.05)
    child.send_signal(signal.SIGINT)
    sent = time.monotonic()
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err[-2000:]
    assert time.monotonic() - sent < 5.0, "Ctrl-C must stop within a step or two"
    assert "Traceback" not in err and err.rstrip().endswith("interrupted"), err[-2000:]
    assert "--resume" in err
    run = open_run(out)
    assert run.last_epoch() >= 2 and [r.epoch for r in run.history] == list(range(1, run.last_epoch() + 1))
    assert not [p for p in (out / "checkpoints").iterdir() if not p.name.startswith("epoch-")]
    run.load_checkpoint()  # the last one is whole
