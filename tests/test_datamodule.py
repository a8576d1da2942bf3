"""MarsLGPRDataModule: validation by sequence, plain PyTorch, Lightning, and DDP shards."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from marslgpr_data import MarsLGPRDataModule
from marslgpr_data.datasets.datamodule import split_validation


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
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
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
    from marslgpr_data import SequenceDataset

    ds = SequenceDataset(h5_world, split="test")
    before = ds[1]["bscan"].clone()
    ds[1]["bscan"].mul_(0)
    assert torch.equal(ds[1]["bscan"], before)
