"""SequenceDataset on files made by synth + convert."""

from __future__ import annotations

import os
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, default_collate

from marslgpr_data import MarsLGPRDataModule, SequenceDataset
from marslgpr_data.datasets import WindowBatch, collate_windows
from marslgpr_data.errors import DataError, MarsLGPRError, ParameterError, UsageError
from marslgpr_data.h5 import open_sequence


def _windows(loader: DataLoader) -> dict[tuple[str, int], torch.Tensor]:
    out = {}
    for batch in loader:
        for seq, index, bscan in zip(batch["sequence"], batch["index"].tolist(), batch["bscan"], strict=True):
            out[(seq, index)] = bscan
    return out


def test_samples_have_the_documented_shapes_and_meaning(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world, split="train")
    assert len(ds.sequences) == 3 and len(ds) > 100
    sample = ds[len(ds) // 2]
    assert sample["bscan"].shape == (10, 200) and sample["bscan"].dtype == torch.float32
    assert sample["step_displacement"].shape == (10,) and sample["step_displacement"][0] == 0
    assert torch.isclose(sample["displacement"], sample["step_displacement"].sum())
    assert sample["target"] is sample["displacement"]
    assert sample["stamps"].dtype == torch.float64 and torch.all(torch.diff(sample["stamps"]) > 0)
    assert sample["valid"] and isinstance(sample["sequence"], str)
    with open_sequence(h5_world / f"{sample['sequence']}.h5") as f:
        steps = f.read("aligned/displacement")[sample["index"] + 1 : sample["index"] + 10]
        wheel = f.read("aligned/wheel_distance")
    assert float(sample["displacement"]) == pytest.approx(steps.sum(), abs=1e-5)
    assert float(sample["wheel_displacement"]) == pytest.approx(
        wheel[sample["index"] + 9] - wheel[sample["index"]], abs=1e-5
    )


def test_windows_stay_inside_one_sequence_and_splits_come_from_the_files(h5_world: Path) -> None:
    train, test = SequenceDataset(h5_world, split="train"), SequenceDataset(h5_world, split="test")
    assert set(train.sequences).isdisjoint(test.sequences) and len(test.sequences) == 1
    everything = SequenceDataset(h5_world)
    assert len(everything) == len(train) + len(test)
    for name in everything.sequences:
        with open_sequence(h5_world / f"{name}.h5") as f:
            rows = f.length("gpr/stamps")
        starts = [everything[i]["index"] for i in everything.windows_of(name)]
        assert max(starts) + 10 <= rows


def test_no_filter_gives_the_stored_traces(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world, split="test", filters=None)
    sample = ds[3]
    with open_sequence(h5_world / f"{sample['sequence']}.h5") as f:
        raw = f.read("gpr/traces")[sample["index"] : sample["index"] + 10]
    np.testing.assert_array_equal(sample["bscan"].numpy(), raw)
    filtered = SequenceDataset(h5_world, split="test")[3]["bscan"]
    assert not torch.equal(filtered, sample["bscan"])


def test_an_epoch_with_two_workers_gets_exactly_the_single_process_windows(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world, split="train")
    single = _windows(DataLoader(ds, batch_size=64, num_workers=0))
    for context in ("fork", "spawn"):
        multi = _windows(DataLoader(ds, batch_size=64, num_workers=2, multiprocessing_context=context))
        assert multi.keys() == single.keys() and len(single) == len(ds)
        for key, bscan in single.items():
            assert torch.equal(bscan, multi[key])


def test_caching_changes_nothing_and_transforms_apply(h5_world: Path) -> None:
    cached = SequenceDataset(h5_world, split="test")
    fresh = SequenceDataset(h5_world, split="test", cache_filtered=False)
    for i in (0, 5, len(cached) - 1):
        assert torch.equal(cached[i]["bscan"], fresh[i]["bscan"])
        assert torch.equal(cached[i]["bscan"], cached[i]["bscan"])
    flipped = SequenceDataset(h5_world, split="test", transforms=lambda s: {**s, "bscan": -s["bscan"]})
    assert torch.equal(flipped[2]["bscan"], -cached[2]["bscan"])
    wheel = SequenceDataset(h5_world, split="test", target="wheel_displacement")
    assert wheel[2]["target"] is not None and torch.equal(wheel[2]["target"], wheel[2]["wheel_displacement"])


def test_stride_and_window_length(h5_world: Path) -> None:
    dense = SequenceDataset(h5_world, split="test", window=5)
    sparse = SequenceDataset(h5_world, split="test", window=5, stride=3)
    assert dense[0]["bscan"].shape == (5, 200)
    assert len(dense) // 3 <= len(sparse) <= len(dense) // 3 + 3


def test_clear_errors(h5_world: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such directory"):
        SequenceDataset(tmp_path / "nowhere")
    with pytest.raises(DataError, match=r"no \.h5 files"):
        SequenceDataset(tmp_path)
    with pytest.raises(UsageError, match="no sequence 01-01-00-00-00"):
        SequenceDataset(h5_world, sequences=["01-01-00-00-00"])
    old = tmp_path / "old"
    old.mkdir()
    source = sorted(h5_world.glob("*.h5"))[0]
    shutil.copy(source, old / source.name)
    with h5py.File(old / source.name, "r+") as f:
        f.attrs["format_version"] = 0
    with pytest.raises(DataError, match=r"format version 0, this toolkit reads versions 1, 2; no marslgpr-data wrote"):
        SequenceDataset(old)
    with h5py.File(old / source.name, "r+") as f:
        f.attrs["format_version"] = 3
    with pytest.raises(DataError, match=r"format version 3.*a newer marslgpr-data wrote it: upgrade the toolkit"):
        SequenceDataset(old)


@pytest.mark.parametrize("how", ["copied-over", "renamed-over"])
def test_a_file_converted_again_after_the_dataset_was_built_is_refused(
    h5_world: Path, tmp_path: Path, how: str
) -> None:
    root = tmp_path / "h5"
    shutil.copytree(h5_world, root)
    ds = SequenceDataset(root, split="train", filters=None)
    first, second, third = ds.sequences
    ds[int(ds.windows_of(third)[0])]  # read before the change: this process keeps the arrays it read

    def replace(target: Path, source: Path) -> None:
        if how == "copied-over":  # the same inode, other bytes (another length)
            shutil.copy(source, target)
        else:  # what a conversion does: a new file renamed into place
            shutil.copy(source, tmp_path / "new.h5")
            os.replace(tmp_path / "new.h5", target)

    replace(root / f"{first}.h5", root / f"{second}.h5")
    replace(root / f"{third}.h5", root / f"{second}.h5")
    worker = pickle.loads(pickle.dumps(ds))  # as a DataLoader hands it to a worker: it reads the files anew
    for dataset in (ds, worker):
        with pytest.raises(DataError, match=rf"{first}\.h5: the file changed since the dataset was built.*build the"):
            dataset[int(dataset.windows_of(first)[0])]
        assert dataset[int(dataset.windows_of(second)[-1])]["sequence"] == second
    assert ds[int(ds.windows_of(third)[-1])]["sequence"] == third
    with pytest.raises(DataError, match=rf"{third}\.h5: the file changed since the dataset was built"):
        worker[int(worker.windows_of(third)[0])]


@pytest.mark.parametrize(
    ("arguments", "parameter"),
    [
        ({"window": 0}, "window"),
        ({"window": 2.5}, "window"),
        ({"stride": 0}, "stride"),
        ({"max_gap_s": 0}, "max_gap_s"),
        ({"filters": "papr"}, "filters"),
        ({"filters": ["gain"]}, "filters"),
        ({"filters": [("sec_gain", {"alpha": 0.01})]}, "filters"),
        ({"filters": [("wavelet_denoise", {"wavelet": "db66"})]}, "filters"),
        ({"split": "val"}, "split"),
        ({"target": "speed"}, "target"),
        ({"sequences": ["01-01-00-00-00"]}, "sequences"),
        ({"sequences": "01-01-00-00-00"}, "sequences"),
        ({"transforms": "flip"}, "transforms"),
        ({"rows": {"01-01-00-00-00": slice(0, 10)}}, "rows"),
        ({"rows": [0, 10]}, "rows"),
    ],
)
def test_a_bad_argument_raises_a_parameter_error_naming_it(
    h5_world: Path, arguments: dict[str, object], parameter: str
) -> None:
    with pytest.raises(MarsLGPRError) as caught:
        SequenceDataset(h5_world, **arguments)
    assert isinstance(caught.value, ParameterError) and isinstance(caught.value, ValueError)
    assert caught.value.parameter == parameter and str(caught.value).startswith(f"{parameter} ")


def test_a_test_sequence_asked_for_in_the_train_split_is_refused(h5_world: Path) -> None:
    (test,) = SequenceDataset(h5_world, split="test").sequences
    with pytest.raises(ParameterError, match=f"sequences names {test}, not of the train split"):
        SequenceDataset(h5_world, split="train", sequences=[test])
    with pytest.raises(ParameterError, match=f"sequence is '{test}', not one of"):
        SequenceDataset(h5_world, split="train").windows_of(test)


def test_one_file_or_a_list_of_files_is_a_root(h5_world: Path, tmp_path: Path) -> None:
    files = sorted(h5_world.glob("*.h5"))
    whole = SequenceDataset(h5_world, filters=None)
    one = SequenceDataset(files[1], filters=None)
    assert one.sequences == [whole.sequences[1]] and len(one) == len(whole.windows_of(whole.sequences[1]))
    assert torch.equal(one[0]["bscan"], whole[int(whole.windows_of(whole.sequences[1])[0])]["bscan"])
    two = SequenceDataset([str(files[2]), files[0]], filters=None)
    assert two.sequences == [whole.sequences[2], whole.sequences[0]]
    assert len(two) == len(whole.windows_of(whole.sequences[0])) + len(whole.windows_of(whole.sequences[2]))
    with pytest.raises(DataError, match="both sequence"):
        SequenceDataset([files[0], files[0]])
    with pytest.raises(DataError, match=r"missing\.h5: no such converted \.h5 file"):
        SequenceDataset([files[0], tmp_path / "missing.h5"])
    (tmp_path / "notes.txt").write_text("not a sequence")
    with pytest.raises(ParameterError, match=r"root is .*notes\.txt, not a directory or a converted \.h5 file"):
        SequenceDataset(tmp_path / "notes.txt")


def test_a_window_longer_than_every_sequence_is_refused_and_one_longer_than_some_warns(h5_world: Path) -> None:
    lengths = {}
    for path in sorted(h5_world.glob("*.h5")):
        with open_sequence(path) as f:
            lengths[f.sequence] = f.length("gpr/stamps")
    longest = max(lengths, key=lambda name: lengths[name])
    with pytest.raises(ParameterError, match=rf"window is .*the longest, {longest}, has {lengths[longest]} traces"):
        SequenceDataset(h5_world, window=lengths[longest] + 1)
    assert len(SequenceDataset(h5_world, window=min(lengths.values()))) >= len(lengths)
    first, second, _ = SequenceDataset(h5_world, split="train").sequences
    with pytest.warns(UserWarning, match=rf"longer than {first} \(5 traces in rows 0:5\): skipped"):
        ds = SequenceDataset(h5_world, split="train", rows={first: slice(0, 5)})
    assert len(ds.windows_of(first)) == 0 and len(ds.windows_of(second)) > 0


@pytest.mark.parametrize("block", [(0, 10), slice(0, 10, 2), slice(0.5, 10)])
def test_rows_must_be_slices_of_consecutive_rows(h5_world: Path, block: object) -> None:
    (name,) = SequenceDataset(h5_world, split="test").sequences
    with pytest.raises(ParameterError, match=f"rows of {name} must be a slice of consecutive rows"):
        SequenceDataset(h5_world, split="test", rows={name: block})  # type: ignore[dict-item]


def test_rows_keep_only_the_windows_inside_them(h5_world: Path) -> None:
    (name,) = SequenceDataset(h5_world, split="test").sequences
    with open_sequence(h5_world / f"{name}.h5") as f:
        rows = f.length("gpr/stamps")
    inside = SequenceDataset(h5_world, split="test", filters=None, rows={name: slice(20, -20)}, stride=3)
    starts = np.array([inside[i]["index"] for i in range(len(inside))])
    assert starts.size and starts.min() >= 20 and starts.max() + 10 <= rows - 20
    assert np.all(np.diff(starts) >= 3)


class _PerItem(torch.utils.data.Dataset):
    """A dataset without ``__getitems__``: the DataLoader fetches a batch one ``ds[i]`` at a time."""

    def __init__(self, dataset: SequenceDataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        return self.dataset[i]


def _assert_same_batch(got: dict, expected: dict) -> None:
    assert list(got) == list(expected)  # the same keys in the same order
    for key, value in expected.items():
        if isinstance(value, torch.Tensor):
            assert isinstance(got[key], torch.Tensor), key
            assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
            torch.testing.assert_close(got[key], value, rtol=0, atol=0, equal_nan=True, msg=key)
        else:
            assert type(got[key]) is type(value) and got[key] == value, key


def _index_sets(ds: SequenceDataset) -> list[list[int]]:
    ends = [int(i) for name in ds.sequences for i in (ds.windows_of(name)[0], ds.windows_of(name)[-1])]
    return [
        np.random.default_rng(1).permutation(len(ds)).tolist(),  # shuffled, every window
        ends[::-1],  # across sequences, the first and last window of each
        [len(ds) - 1, 0, -1, -len(ds), 5, 5],  # negative and repeated indices
        [3],
    ]


@pytest.mark.parametrize(
    "options",
    [{}, {"cache_filtered": False}, {"filters": None}, {"target": "step_displacement"}, {"window": 5, "stride": 3}],
)
def test_a_batch_fetched_at_once_is_the_batch_of_its_samples_one_by_one(h5_world: Path, options: dict) -> None:
    batched, single = SequenceDataset(h5_world, **options), SequenceDataset(h5_world, **options)
    for indices in _index_sets(batched):
        samples = batched.__getitems__(indices)
        one_by_one = [single[i] for i in indices]
        assert isinstance(samples, WindowBatch) and len(samples) == len(indices)
        for sample, alone in zip(samples, one_by_one, strict=True):
            assert sample["target"] is sample[batched.target]
            _assert_same_batch(sample, alone)  # each sample as ds[i] gives it, types and all
        _assert_same_batch(default_collate(samples), default_collate(one_by_one))
        _assert_same_batch(collate_windows(samples), default_collate(one_by_one))  # the gathered batch as it is
    assert batched.__getitems__([]) == []
    with pytest.raises(IndexError):
        batched.__getitems__([0, len(batched)])
    with pytest.raises(IndexError):
        batched.__getitems__([-len(batched) - 1])


def test_changing_a_batched_sample_does_not_change_the_cache(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world, split="test")
    before = ds[1]["bscan"].clone()
    ds.__getitems__([1, 2])[0]["bscan"].mul_(0)
    assert torch.equal(ds.__getitems__([1])[0]["bscan"], before) and torch.equal(ds[1]["bscan"], before)


def test_with_transforms_a_batch_falls_back_to_one_sample_at_a_time(h5_world: Path) -> None:
    seen = []

    def negate(sample: dict) -> dict:
        seen.append(tuple(sample["bscan"].shape))
        return {**sample, "bscan": -sample["bscan"]}

    plain = SequenceDataset(h5_world, split="train")
    ds = SequenceDataset(h5_world, split="train", transforms=negate)
    indices = _index_sets(ds)[1]
    batch = next(iter(DataLoader(ds, batch_size=len(indices), sampler=indices)))
    assert seen == [(10, 200)] * len(indices)  # one sample per call, never a batch
    expected = default_collate([plain[i] for i in indices])
    expected["bscan"] = -expected["bscan"]
    _assert_same_batch(batch, expected)


@pytest.mark.parametrize("collate", [None, collate_windows])
@pytest.mark.parametrize("workers", [0, 2])
@pytest.mark.parametrize("cache_filtered", [True, False])
def test_a_dataloader_gives_the_same_batches_as_one_fetching_sample_by_sample(
    h5_world: Path, workers: int, cache_filtered: bool, collate: object
) -> None:
    def batches(dataset: torch.utils.data.Dataset, collate_fn: object = None) -> list[dict]:
        loader = DataLoader(
            dataset,
            batch_size=48,
            shuffle=True,
            num_workers=workers,
            generator=torch.Generator().manual_seed(4),
            collate_fn=collate_fn,  # type: ignore[arg-type]
        )
        return list(loader)

    options = {"split": "train", "cache_filtered": cache_filtered}
    got, expected = (
        batches(SequenceDataset(h5_world, **options), collate),
        batches(_PerItem(SequenceDataset(h5_world, **options))),
    )
    assert len(got) == len(expected) > 2 and len(got[-1]["bscan"]) < 48  # a short last batch too
    for a, b in zip(got, expected, strict=True):
        _assert_same_batch(a, b)


def test_the_datamodule_loaders_give_the_batches_of_their_samples(h5_world: Path) -> None:
    dm = MarsLGPRDataModule(h5_world, batch_size=40, val_sequences=1, num_workers=2)
    dm.setup()
    loaders = {"train": (dm.train, dm.train_dataloader()), "val": (dm.val, dm.val_dataloader())}
    loaders["test"] = (dm.test, dm.test_dataloader())
    for name, (dataset, loader) in loaders.items():
        position = {(dataset.sequences[k], int(s)): i for i, (k, s) in enumerate(dataset._index.tolist())}
        fresh, seen = SequenceDataset(h5_world, sequences=dataset.sequences), 0
        for batch in loader:
            indices = [position[key] for key in zip(batch["sequence"], batch["index"].tolist(), strict=True)]
            _assert_same_batch(batch, default_collate([fresh[i] for i in indices]))
            seen += len(indices)
        assert seen == len(dataset), name


def test_a_batch_across_a_masked_stretch_has_the_validity_of_each_window(h5_world: Path, tmp_path: Path) -> None:
    root = tmp_path / "h5"
    shutil.copytree(h5_world, root)
    first = sorted(root.glob("*.h5"))[0]
    with h5py.File(first, "r+") as f:
        f["aligned/valid"][20:23] = False  # a stretch the reference does not cover
    batched, single = (SequenceDataset(root, require_reference=False) for _ in range(2))
    indices = np.random.default_rng(2).permutation(len(batched)).tolist()
    expected = default_collate([single[i] for i in indices])
    assert 0 < int((~expected["valid"]).sum()) < len(indices)
    _assert_same_batch(default_collate(batched.__getitems__(indices)), expected)


def test_a_sample_changed_in_place_never_changes_the_dataset_even_unfiltered(h5_world: Path) -> None:
    """The paper's no-filter ablation without the cache hands out the file's traces: as a copy."""
    ds = SequenceDataset(h5_world, filters=None, cache_filtered=False)
    before = ds[5]["bscan"].clone()
    ds[5]["bscan"].mul_(0)
    ds.__getitems__([4, 5])[1]["bscan"].mul_(0)
    assert torch.equal(ds[5]["bscan"], before) and torch.equal(ds[6]["bscan"][:-1], before[1:])


def test_changing_the_filters_or_the_cache_after_use_takes_effect(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world)
    paper = ds[3]["bscan"].clone()
    ds.filters = None
    assert torch.equal(ds[3]["bscan"], SequenceDataset(h5_world, filters=None)[3]["bscan"])
    ds.filters, ds.cache_filtered = "paper", False
    assert torch.equal(ds[3]["bscan"], paper)
    ds.cache_filtered = True
    assert torch.equal(ds.__getitems__([3])[0]["bscan"], paper)


def test_window_targets_are_the_samples_without_their_bscans(h5_world: Path) -> None:
    ds = SequenceDataset(h5_world)
    name = ds.sequences[1]
    targets = ds.window_targets(name)
    samples = [ds[int(i)] for i in ds.windows_of(name)]
    assert targets["index"].tolist() == [s["index"] for s in samples]
    for key in ("displacement", "wheel_displacement"):
        np.testing.assert_array_equal(targets[key], [s[key].item() for s in samples])
    assert targets["valid"].tolist() == [s["valid"] for s in samples]
    with pytest.raises(ParameterError, match="sequence"):
        ds.window_targets("nope")
