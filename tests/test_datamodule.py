"""MarsLGPRDataModule: validation by sequence, plain PyTorch, Lightning, and DDP shards."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from marslgpr_data import MarsLGPRDataModule, SequenceDataset
from marslgpr_data.datasets.datamodule import split_validation
from marslgpr_data.errors import MarsLGPRError, ParameterError
from marslgpr_data.h5 import open_sequence


def test_validation_is_split_by_sequence_and_seeded(h5_world: Path) -> None:
    dm = MarsLGPRDataModule(h5_world, batch_size=32, val_sequences=1, seed=3)
    dm.setup("fit")
    assert len(dm.val.sequences) == 1 and len(dm.train.sequences) == 2
    assert set(dm.train.sequences).isdisjoint(dm.val.sequences)
    again = MarsLGPRDataModule(h5_world, val_sequences=1, seed=3)
    again.setup("fit")
    assert again.val.sequences == dm.val.sequences
    dm.setup("test")
    assert set(dm.test.sequences).isdisjoint(dm.train.sequences + dm.val.sequences)
    draws = {tuple(split_validation(["a", "b", "c", "d", "e"], 2, seed)[1]) for seed in range(20)}
    assert len(draws) > 3  # the seed matters


def test_a_plain_pytorch_loop(h5_world: Path) -> None:
    dm = MarsLGPRDataModule(h5_world, batch_size=64)
    dm.setup("fit")
    model = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(2000, 1))
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    seen = 0
    for batch in dm.train_dataloader():
        loss = torch.nn.functional.mse_loss(model(batch["bscan"]).squeeze(-1), batch["displacement"])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        seen += len(batch["bscan"])
    assert seen == len(dm.train)


def test_lightning_fast_dev_run(h5_world: Path) -> None:
    lightning = pytest.importorskip("lightning", reason="Lightning is the optional 'lightning' extra")

    class Tiny(lightning.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.net = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(2000, 1))

        def training_step(self, batch, _):  # type: ignore[no-untyped-def]
            return torch.nn.functional.mse_loss(self.net(batch["bscan"]).squeeze(-1), batch["displacement"])

        def validation_step(self, batch, _):  # type: ignore[no-untyped-def]
            self.log(
                "val_loss", torch.nn.functional.mse_loss(self.net(batch["bscan"]).squeeze(-1), batch["displacement"])
            )

        def configure_optimizers(self):  # type: ignore[no-untyped-def]
            return torch.optim.Adam(self.parameters(), lr=1e-3)

    dm = MarsLGPRDataModule(h5_world, batch_size=16)
    assert isinstance(dm, lightning.LightningDataModule)
    trainer = lightning.Trainer(
        fast_dev_run=True, accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False
    )
    trainer.fit(Tiny(), datamodule=dm)
    assert trainer.state.finished


RANK = textwrap.dedent(
    """
    import json, sys, torch.distributed as dist
    from marslgpr_data import MarsLGPRDataModule
    rank, port, root, out = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4]
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    dm = MarsLGPRDataModule(root, batch_size=16, seed=5)
    dm.setup("fit")
    seen = [(s, int(i)) for b in dm.train_dataloader() for s, i in zip(b["sequence"], b["index"])]
    json.dump(seen, open(out, "w"))
    dist.barrier()
    dist.destroy_process_group()
    """
)


def test_under_ddp_each_rank_reads_its_own_shard(h5_world: Path, tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    outs = [tmp_path / f"rank{r}.json" for r in (0, 1)]
    procs = [
        subprocess.Popen([sys.executable, "-c", RANK, str(r), str(port), str(h5_world), str(outs[r])]) for r in (0, 1)
    ]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    shards = [{tuple(x) for x in json.loads(o.read_text())} for o in outs]
    dm = MarsLGPRDataModule(h5_world, seed=5)
    dm.setup("fit")
    assert shards[0].isdisjoint(shards[1])
    assert len(shards[0] | shards[1]) == len(dm.train)
    assert abs(len(shards[0]) - len(shards[1])) <= 1


def test_each_epoch_of_a_plain_loop_shuffles_anew_and_reproducibly(h5_world: Path) -> None:
    def orders(seed: int) -> list[list[tuple[str, int]]]:
        dm = MarsLGPRDataModule(h5_world, batch_size=4096, seed=seed, filters=None)
        dm.setup("fit")
        return [
            list(zip(b["sequence"], b["index"].tolist(), strict=True))
            for b in (next(iter(dm.train_dataloader())) for _ in range(2))
        ]

    first, again = orders(1), orders(1)
    assert first[0] != first[1]  # epoch 2 is not epoch 1 again
    assert first == again  # and the run is reproducible


def test_no_validation_sequences_gives_an_empty_validation_loader(h5_world: Path) -> None:
    dm = MarsLGPRDataModule(h5_world, val_sequences=0)
    dm.setup("fit")
    assert dm.val is None and dm.val_dataloader() == []


def test_changing_a_sample_does_not_change_the_cache(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world, split="test")
    before = ds[1]["bscan"].clone()
    ds[1]["bscan"].mul_(0)
    assert torch.equal(ds[1]["bscan"], before)


def _one_training_sequence(h5_world: Path, root: Path) -> Path:
    """A copy of one training sequence and the test sequence, like `make demo`'s output."""
    root.mkdir()
    train = SequenceDataset(h5_world, split="train").sequences[0]
    (test,) = SequenceDataset(h5_world, split="test").sequences
    for name in (train, test):
        shutil.copy(h5_world / f"{name}.h5", root / f"{name}.h5")
    return root


@pytest.mark.parametrize(("window", "stride"), [(10, 1), (5, 3)])
def test_a_lone_training_sequence_is_validated_on_its_end_with_a_window_apart(
    h5_world: Path, tmp_path: Path, window: int, stride: int
) -> None:
    root = _one_training_sequence(h5_world, tmp_path / "h5")
    dm = MarsLGPRDataModule(root, batch_size=16, window=window, stride=stride)
    with pytest.warns(UserWarning, match=r"1 training sequence, too few .*validating on the end of .*rows \d+:\d+"):
        dm.setup("fit")
    assert dm.val is not None and len(dm.val) > 0 and len(dm.train) > 0
    assert dm.train.sequences == dm.val.sequences
    (name,) = dm.train.sequences
    with open_sequence(root / f"{name}.h5") as f:
        rows = f.length("gpr/stamps")
    train = sorted(dm.train[i]["index"] for i in range(len(dm.train)))
    val = sorted(dm.val[i]["index"] for i in range(len(dm.val)))
    assert val[0] - (train[-1] + window) >= window  # every trace on one side, a window of traces between
    assert val[-1] + window <= rows and val[0] >= rows - max(window, round(0.15 * rows))
    assert dm.val.rows[name].stop == rows and dm.train.rows[name].stop + window == dm.val.rows[name].start
    errors = [b["displacement"] for b in dm.val_dataloader()]
    assert torch.cat(errors).numel() == len(dm.val)  # what docs/loading.md's loop does with them


def test_whole_sequences_are_still_held_out_when_there_are_enough(h5_world: Path) -> None:
    dm = MarsLGPRDataModule(h5_world)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dm.setup("fit")
    assert len(dm.val.sequences) == 1 and dm.val.rows == {} and dm.train.rows == {}


@pytest.mark.parametrize(
    ("val_sequences", "match"),
    [
        (3, "val_sequences is 3, but there are 3 training sequences and one must stay for training"),
        (7, "val_sequences is 7"),
        (1.0, "val_sequences as a fraction must lie strictly between 0 and 1"),
        (0.0, "val_sequences as a fraction must lie strictly between 0 and 1"),
        (-1, "val_sequences must be a count of at least 0"),
        (True, "val_sequences must be a count, a fraction or a list of names"),
        ("01-01-00-00-00", "not one name"),
        (["01-01-00-00-00"], "val_sequences names 01-01-00-00-00, not among the training sequences"),
        ("every", "val_sequences names every training sequence"),
    ],
)
def test_impossible_validation_settings_are_refused(h5_world: Path, val_sequences: object, match: str) -> None:
    if val_sequences == "every":
        val_sequences = SequenceDataset(h5_world, split="train").sequences
    with pytest.raises(ParameterError, match=match):
        MarsLGPRDataModule(h5_world, val_sequences=val_sequences).setup("fit")  # type: ignore[arg-type]


def test_holding_out_more_than_a_lone_sequence_has_is_refused(h5_world: Path, tmp_path: Path) -> None:
    root = _one_training_sequence(h5_world, tmp_path / "h5")
    with pytest.raises(ParameterError, match="val_sequences is 1, but there is 1 training sequence"):
        MarsLGPRDataModule(root, val_sequences=1).setup("fit")
    with pytest.raises(ParameterError, match=r"val_sequences is 0\.95, and .*, the only training sequence, has"):
        MarsLGPRDataModule(root, val_sequences=0.95).setup("fit")
    dm = MarsLGPRDataModule(root, val_sequences=0)
    dm.setup("fit")
    assert dm.val is None and dm.val_dataloader() == []


def test_dataset_options_are_forwarded_to_every_dataset(h5_world: Path) -> None:
    def negate(sample: dict) -> dict:
        return {**sample, "bscan": -sample["bscan"]}

    with open_sequence(sorted(h5_world.glob("*.h5"))[0]) as f:
        gap = float(np.quantile(np.diff(f.read("gpr/stamps")), 0.9))  # some windows span a longer step
    options = {"max_gap_s": gap, "require_reference": False}
    dm = MarsLGPRDataModule(h5_world, val_sequences=1, cache_filtered=False, transforms=negate, **options)
    dm.setup()
    for dataset in (dm.train, dm.val, dm.test):
        assert dataset.transforms is negate and not dataset.cache_filtered and not dataset.require_reference
    plain = SequenceDataset(h5_world, sequences=dm.train.sequences, **options)
    assert 0 < len(dm.train) == len(plain) < len(SequenceDataset(h5_world, sequences=dm.train.sequences))
    assert torch.equal(dm.train[3]["bscan"], -plain[3]["bscan"])


@pytest.mark.parametrize(
    ("arguments", "parameter"),
    [
        ({"max_gap": 1.0}, "max_gap"),
        ({"split": "train"}, "split"),
        ({"rows": {}}, "rows"),
        ({"batch_size": 0}, "batch_size"),
        ({"num_workers": -1}, "num_workers"),
        ({"seed": 1.5}, "seed"),
        ({"window": 0}, "window"),
        ({"stride": 0}, "stride"),
        ({"max_gap_s": -1.0}, "max_gap_s"),
        ({"filters": "papr"}, "filters"),
        ({"target": "speed"}, "target"),
        ({"transforms": 3}, "transforms"),
        ({"val_sequences": 1.5}, "val_sequences"),
    ],
)
def test_a_bad_or_unknown_option_is_refused_when_the_module_is_made(
    h5_world: Path, arguments: dict[str, object], parameter: str
) -> None:
    with pytest.raises(MarsLGPRError) as caught:
        MarsLGPRDataModule(h5_world, **arguments)
    assert isinstance(caught.value, ParameterError) and caught.value.parameter == parameter
    if parameter == "max_gap":
        assert "max_gap_s, require_reference, cache_filtered" in str(caught.value)


def test_an_unknown_stage_is_refused(h5_world: Path) -> None:
    with pytest.raises(ParameterError, match="stage must be one of fit, validate, test, predict"):
        MarsLGPRDataModule(h5_world).setup("train")
