"""Go2DataModule: route-level splits, batches, seeded order, drop_last rule, describe and fingerprint."""

from __future__ import annotations

import warnings

import pytest
import torch

from seqdeepipc.data import layout
from seqdeepipc.data.datamodule import EpochShuffleSampler, Go2DataModule, authors_drop_last

SMALL = dict(seq_gap=1, wp_gap=1, n_waypoints=2, bearing_gap=1, input_size=(2, 4))


@pytest.fixture
def split_root(root, write_route):
    write_route("train", "a", 8)  # K=3 small: 3 windows
    write_route("train", "b", 11)  # 6 windows
    write_route("val", "c", 9)  # 4 windows
    write_route("test", "d", 8)  # 3 windows
    return root


def _order(loader) -> list[tuple[str, str]]:
    return [(m["route"], m["stem"]) for batch in loader for m in batch["meta"]]


def test_splits_are_route_folders(split_root):
    dm = Go2DataModule(split_root, seq_len=3, **SMALL)
    dm.setup("fit")
    assert set(dm.datasets) == {"train", "val"}
    dm.setup("test")
    assert dm.dataset("train").index.routes == ["a", "b"]
    assert dm.dataset("val").index.routes == ["c"]
    assert dm.dataset("test").index.routes == ["d"]
    assert [len(dm.dataset(s)) for s in layout.SPLITS] == [9, 4, 3]


def test_train_batches_follow_the_schema(split_root):
    dm = Go2DataModule(split_root, seq_len=3, batch_size=4, **SMALL)
    batches = list(dm.train_dataloader())
    assert [b["rgb"].shape[0] for b in batches] == [4, 4]  # 9 % 4 == 1: the authors drop the last batch
    b = batches[0]
    assert b["rgb"].shape == (4, 3, 3, 2, 4) and b["rgb"].dtype == torch.uint8
    assert b["points"].shape == (4, 3, 2, 2, 4) and b["seg"].shape == (4, 3, 2, 4)
    assert b["waypoints"].shape == (4, 2, 2) and b["control"].shape == (4, 3) and b["command"].shape == (4,)
    assert len(b["meta"]) == 4 and all(m["split"] == "train" for m in b["meta"])


def test_val_and_test_run_in_frame_order(split_root):
    dm = Go2DataModule(split_root, seq_len=3, batch_size=3, **SMALL)
    assert _order(dm.val_dataloader()) == [("c", "00003"), ("c", "00004"), ("c", "00005"), ("c", "00006")]
    assert _order(dm.test_dataloader()) == [("d", "00003"), ("d", "00004"), ("d", "00005")]


def test_shuffle_is_a_function_of_seed_and_epoch(split_root):
    def order(seed, epoch):
        dm = Go2DataModule(split_root, seq_len=3, batch_size=2, seed=seed, drop_last=False, **SMALL)
        loader = dm.train_dataloader()
        loader.sampler.set_epoch(epoch)
        return _order(loader)

    a0, a1 = order(0, 0), order(0, 1)
    assert order(0, 0) == a0 and order(0, 1) == a1
    assert sorted(a0) == sorted(a1) and len(set(a0)) == 9
    assert a0 != a1
    assert order(7, 0) != a0
    assert a0 != sorted(a0)  # shuffled at all


def test_sampler_permutation():
    s = EpochShuffleSampler(10, seed=3)
    first = list(s)
    assert sorted(first) == list(range(10)) and list(s) == first and len(s) == 10
    s.set_epoch(1)
    assert list(s) != first


def test_workers_give_the_same_batches(split_root):
    kw = dict(seq_len=3, batch_size=2, seed=5, drop_last=False, **SMALL)
    serial = list(Go2DataModule(split_root, num_workers=0, **kw).train_dataloader())
    parallel = list(Go2DataModule(split_root, num_workers=2, **kw).train_dataloader())
    assert [b["meta"] for b in serial] == [b["meta"] for b in parallel]
    for s, p in zip(serial, parallel):
        assert torch.equal(s["rgb"], p["rgb"]) and torch.equal(s["waypoints"], p["waypoints"])


@pytest.mark.parametrize(
    "n, batch, expected", [(11, 5, True), (12, 5, False), (10, 5, False), (9, 4, True), (5, 1, False)]
)
def test_authors_drop_last_rule(n, batch, expected):
    assert authors_drop_last(n, batch) is expected


def test_drop_last_switch(split_root):
    kw = dict(seq_len=3, batch_size=4, **SMALL)  # 9 training windows
    assert len(Go2DataModule(split_root, drop_last="authors", **kw).train_dataloader()) == 2
    assert len(Go2DataModule(split_root, drop_last=False, **kw).train_dataloader()) == 3
    assert len(Go2DataModule(split_root, drop_last=True, **{**kw, "batch_size": 2}).train_dataloader()) == 4
    assert len(Go2DataModule(split_root, drop_last="authors", **kw).val_dataloader()) == 1  # never on val
    with pytest.raises(ValueError, match="drop_last must be"):
        Go2DataModule(split_root, drop_last="yes", **kw)


def test_limit_routes(split_root):
    dm = Go2DataModule(split_root, seq_len=3, limit_routes=1, **SMALL)
    assert dm.dataset("train").index.routes == ["a"] and len(dm.dataset("train")) == 3


def test_frame_rate_from_metadata_then_argument_then_one_hz(split_root):
    assert Go2DataModule(split_root, **SMALL).frame_rate_hz == 1.0
    assert Go2DataModule(split_root, frame_rate_hz=2.5, **SMALL).frame_rate_hz == 2.5
    layout.write_metadata(split_root, frame_rate_hz=4.0)
    dm = Go2DataModule(split_root, seq_len=3, **SMALL)
    assert dm.frame_rate_hz == 4.0 and dm.params.frame_rate_hz == 4.0
    # 1 m per frame at 4 Hz, bearing_gap 1: 4 m/s
    assert dm.dataset("train").index.speed.tolist() == pytest.approx([4.0] * 9, rel=1e-5)
    with pytest.warns(UserWarning, match="frame_rate_hz 4.0 overrides the given 2.0"):
        assert Go2DataModule(split_root, frame_rate_hz=2.0, **SMALL).frame_rate_hz == 4.0


def test_describe(split_root, write_route):
    write_route("train", "short", 4)
    dm = Go2DataModule(split_root, seq_len=3, **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = dm.describe()
    assert d["splits"]["train"]["routes"] == 3 and d["splits"]["train"]["frames"] == 23
    assert d["splits"]["train"]["windows"] == 9
    assert d["splits"]["train"]["windows_per_route"] == {"a": 3, "b": 6, "short": 0}
    assert d["splits"]["train"]["skipped_routes"] == [{"route": "short", "frames": 4}]
    assert d["splits"]["val"]["commands"] == {"straight": 4, "left": 0, "right": 0}
    assert d["fingerprint"] == dm.fingerprint() and d["params"]["seq_len"] == 3
    assert d["frame_rate_hz"] == 1.0


def test_fingerprint_tracks_metadata_and_route_names(split_root, write_route):
    fp = Go2DataModule(split_root, **SMALL).fingerprint()
    assert len(fp) == 12
    assert Go2DataModule(split_root, seq_len=1, **SMALL).fingerprint() == fp  # not the sampling
    write_route("val", "e", 8)
    fp2 = Go2DataModule(split_root, **SMALL).fingerprint()
    assert fp2 != fp
    layout.write_metadata(split_root, generator="x")
    assert Go2DataModule(split_root, **SMALL).fingerprint() not in (fp, fp2)


def test_missing_root(tmp_path):
    with pytest.raises(FileNotFoundError, match="dataset root not found"):
        Go2DataModule(tmp_path / "nope")


@pytest.mark.filterwarnings("ignore:You passed in a .val_dataloader.")
def test_lightning_advances_the_epoch_of_the_sampler(split_root):
    import lightning as L

    class Recorder(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))
            self.seen: list[list[tuple[str, str]]] = []

        def on_train_epoch_start(self):
            self.seen.append([])

        def training_step(self, batch, _):
            self.seen[-1] += [(m["route"], m["stem"]) for m in batch["meta"]]
            return (self.w * batch["waypoints"].sum()).sum()

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.0)

    dm = Go2DataModule(split_root, seq_len=3, batch_size=3, seed=1, drop_last=False, **SMALL)
    model = Recorder()
    quiet = dict(
        enable_progress_bar=False, enable_model_summary=False, enable_checkpointing=False, logger=False
    )
    trainer = L.Trainer(max_epochs=2, accelerator="cpu", limit_val_batches=0, **quiet)
    trainer.fit(model, datamodule=dm)
    loader = Go2DataModule(
        split_root, seq_len=3, batch_size=3, seed=1, drop_last=False, **SMALL
    ).train_dataloader()
    expected = []
    for epoch in range(2):
        loader.sampler.set_epoch(epoch)
        expected.append(_order(loader))
    assert model.seen == expected and expected[0] != expected[1]
