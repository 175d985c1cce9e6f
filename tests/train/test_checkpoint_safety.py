"""Checkpoints that nothing can hijack or silently corrupt (issue 50 points 1, 2, 6, 7): no pickle, a SHA-256
manifest with fallback, pointers inside the run folder, clear I/O errors, CPU loading, an incremental replay."""
from __future__ import annotations

import errno
import json
import os
import pickle
import random
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from bbhgg.replay import HindsightReplayBuffer, goal_reward
from bbhgg.serialization import decode_tree, encode_tree, read_state, write_state
from bbhgg.train import CheckpointError, load_checkpoint, save_checkpoint
from bbhgg.train.checkpoint import CheckpointWarning, list_checkpoints, verify_checkpoint

T = 5


def _episodes(n: int, first: int = 0) -> TensorDict:
    ids = torch.arange(first, first + n, dtype=torch.float32)[:, None].expand(n, T)
    t = torch.arange(T, dtype=torch.float32)[None].expand(n, T)
    ag = torch.stack([ids, t * 0.01, torch.zeros_like(t)], -1)
    done = torch.arange(T).eq(T - 1).expand(n, T)[..., None]
    return TensorDict({
        "observation": torch.randn(n, T, 4), "desired_goal": torch.rand(n, T, 3), "achieved_goal": ag,
        "action": torch.randn(n, T, 2), "collision": torch.rand(n, T, 1) > 0.5,
        "next": {"observation": torch.randn(n, T, 4), "desired_goal": torch.rand(n, T, 3),
                 "achieved_goal": ag + 0.01, "reward": -torch.ones(n, T, 1), "done": done.clone(),
                 "terminated": torch.zeros(n, T, 1, dtype=torch.bool)}}, [n, T])


def _buffer(**kw) -> HindsightReplayBuffer:
    return HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=kw.pop("capacity", 6), batch_size=16, **kw)


def _state(step: int = 1) -> dict:
    opt = torch.optim.Adam([torch.nn.Parameter(torch.randn(3))])
    opt.param_groups[0]["params"][0].grad = torch.ones(3)
    opt.step()
    return {"loss": {"actor.w": torch.randn(3, 2), "count": torch.tensor(7, dtype=torch.int64)},
            "opt_actor": opt.state_dict(), "counters": {"cycle": step, "best_success": -1.0, "reached_at": None},
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()[1].tolist(),
                    "python": random.getstate()[1], "envs": [json.dumps({"state": 1})]},
            "tests": {"seed": 3, "pending": [(2, {"w": torch.ones(2)}, {"counters": {"cycle": 2}})]}}


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, dict):
        return type(b) is dict and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return type(a) is type(b) and a == b


# -- the codec -------------------------------------------------------------------------------------------------
def test_codec_round_trip_is_exact(tmp_path):
    state = {**_state(), "mixed": {0: "a", "1": (1, 2.5, None, True), (1, 2): [float("nan"), float("-inf")]},
             "np": np.arange(6, dtype=np.uint32).reshape(2, 3), "npf": np.float32(0.5), "big": 2 ** 70,
             "dtypes": [torch.zeros(2, dtype=d) for d in (torch.bool, torch.uint8, torch.int16, torch.float64,
                                                         torch.bfloat16, torch.float16)],
             "empty": torch.zeros(0, 3), "scalar": torch.tensor(1.5), "view": torch.arange(10)[::3]}
    write_state(tmp_path, state)
    back = read_state(tmp_path)
    assert _same(state, back)
    np.random.set_state(("MT19937", np.asarray(back["rng"]["numpy"], dtype=np.uint32), 624, 0, 0.0))
    torch.set_rng_state(back["rng"]["torch"])
    random.setstate((3, back["rng"]["python"], None))
    with pytest.raises(TypeError, match=r"state\['bad'\]: a object"):
        encode_tree({"bad": object()})
    tree, tensors = encode_tree({"w": torch.ones(1)})
    with pytest.raises(ValueError, match="does not hold"):
        decode_tree(tree, {})


# -- the manifest: every damage is found, named, and the previous checkpoint is used ---------------------------
def _two(run: Path) -> Path:
    save_checkpoint(run, 1, _state(1))
    return save_checkpoint(run, 2, _state(2), extra_dirs={"extra": lambda p: (p / "notes.txt").write_text("x")})


@pytest.mark.parametrize("damage, reason, name", [
    *[(d, r, n) for n in ("state.safetensors", "state.json", "extra/notes.txt")
      for d, r in (("flip", "SHA-256 differs"), ("truncate", "truncated"), ("delete", "missing"))],
    ("extra", "not in the manifest", None), ("manifest", "manifest.json is unparsable", None),
    ("nomanifest", "manifest.json: missing", None), ("nan", "non-finite", None),
])
def test_damaged_checkpoint_falls_back_naming_the_file(tmp_path, damage, reason, name):
    folder = _two(tmp_path)
    f = folder / name if name else None
    if damage == "flip":
        data = bytearray(f.read_bytes())
        data[len(data) // 2: len(data) // 2 + 16] = bytes(b ^ 0xFF for b in data[len(data) // 2: len(data) // 2 + 16])
        f.write_bytes(bytes(data))
    elif damage == "truncate":
        f.write_bytes(f.read_bytes()[:-3])
    elif damage == "delete":
        f.unlink()
    elif damage == "extra":
        name = "extra/more.dat"
        (folder / name).write_bytes(b"zz")
    elif damage == "manifest":
        name = "manifest.json"
        (folder / name).write_text("{not json")
    elif damage == "nomanifest":
        name = "manifest.json"
        (folder / name).unlink()
    elif damage == "nan":                                    # NaN weights with a manifest that agrees
        name = "state.safetensors"
        state = read_state(folder)
        state["loss"]["actor.w"][0, 0] = float("nan")
        for p in ("state.json", "state.safetensors", "manifest.json"):
            (folder / p).unlink()
        write_state(folder, state)
        m = {"format": "bbhgg-checkpoint-1", "tag": "latest", "step": 2, "files": {
            p.relative_to(folder).as_posix(): {"sha256": __import__("hashlib").sha256(p.read_bytes()).hexdigest(),
                                               "size": p.stat().st_size}
            for p in folder.rglob("*") if p.is_file()}}
        (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.warns(CheckpointWarning) as w:
        state, used = load_checkpoint(tmp_path)
    assert used.name == "latest-000001" and state["counters"]["cycle"] == 1
    msg = str(w[0].message)
    assert len(w) == 1 and reason in msg and f"latest-000002/{name}" in msg, msg


def test_planted_pickle_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    run = tmp_path / "run"
    folder = _two(run)
    (folder / "extra" / "prefetch.pkl").write_bytes(pickle.dumps(Payload()))
    (folder / "state.safetensors").write_bytes(pickle.dumps(Payload()))        # replacing a listed file too
    with pytest.warns(CheckpointWarning, match=r"latest-000002/extra/prefetch.pkl: a pickle file, refused"):
        state, used = load_checkpoint(run)
    assert used.name == "latest-000001" and not marker.exists()
    (used / "state.pt").write_bytes(pickle.dumps(Payload()))                     # no fallback left
    with pytest.raises(CheckpointError, match="no intact 'latest' checkpoint") as e, pytest.warns(CheckpointWarning):
        load_checkpoint(run)
    assert "latest-000001/state.pt: a pickle file, refused" in str(e.value) and not marker.exists()


def test_none_intact_is_one_clear_error_with_every_reason(tmp_path):
    folder = _two(tmp_path)
    (folder / "state.json").unlink()
    (list_checkpoints(tmp_path)[0] / "state.safetensors").write_bytes(b"")
    with pytest.raises(CheckpointError) as e, pytest.warns(CheckpointWarning):
        load_checkpoint(tmp_path)
    assert "latest-000002/state.json: missing" in str(e.value) and "latest-000001/state.safetensors" in str(e.value)


@pytest.mark.parametrize("pointer", ["../elsewhere-000002", "/tmp/latest-000002", "latest-000002/../../x",
                                     "best-000001", "latest-000009", "link"])
def test_pointer_outside_the_run_folder_is_refused(tmp_path, pointer):
    run = tmp_path / "run"
    save_checkpoint(run, 1, _state(1))
    outside = tmp_path / "elsewhere-000002"                      # an intact checkpoint outside the run folder
    save_checkpoint(tmp_path / "other", 2, _state(99))
    os.replace(tmp_path / "other" / "latest-000002", outside)
    if pointer == "link":                                        # a folder of the right name linking outside
        (run / "latest-000002").symlink_to(outside)
        pointer = "latest-000002"
    (run / "latest").write_text(pointer + "\n")
    with pytest.warns(CheckpointWarning, match="pointer latest"):
        state, used = load_checkpoint(run)
    assert used == run / "latest-000001" and state["counters"]["cycle"] == 1
    with pytest.raises(CheckpointError, match="neither a checkpoint tag"):
        load_checkpoint(run, "../other")


# -- writing: clear I/O errors, nothing half-done, rotation by step --------------------------------------------
@pytest.mark.parametrize("where", ["write", "fsync", "writer"])
def test_disk_full_is_one_clear_error_and_keeps_latest(tmp_path, monkeypatch, where):
    save_checkpoint(tmp_path, 1, _state(1))
    real_write, real_fsync = os.write, os.fsync

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    if where == "write":
        calls = {"n": 0}

        def write(fd, data):                         # the first write goes through, then the disk is full
            calls["n"] += 1
            return real_write(fd, data) if calls["n"] == 1 else full()
        monkeypatch.setattr(os, "write", write)
    elif where == "fsync":
        monkeypatch.setattr(os, "fsync", full)
    extra = {"replay": lambda p: full()} if where == "writer" else None
    with pytest.raises(CheckpointError, match=r"cannot write checkpoint .*latest-000002: No space left on device "
                                              r"\[errno 28 ENOSPC\]"):
        save_checkpoint(tmp_path, 2, _state(2), extra_dirs=extra)
    monkeypatch.setattr(os, "write", real_write)
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest", "latest-000001"]     # no temporary folder
    assert (tmp_path / "latest").read_text().strip() == "latest-000001"
    assert load_checkpoint(tmp_path)[0]["counters"]["cycle"] == 1


def test_rotation_never_deletes_a_newer_checkpoint(tmp_path):
    for step in (5, 6, 7):                           # an older, longer run's checkpoints
        save_checkpoint(tmp_path, step, {"s": step})
    for step in (1, 2, 3):                           # a new run into the same folder
        save_checkpoint(tmp_path, step, {"s": step}, keep=2)
    assert [p.name for p in list_checkpoints(tmp_path)] == ["latest-000002", "latest-000003", "latest-000006",
                                                            "latest-000007"]
    assert load_checkpoint(tmp_path)[0]["s"] == 3    # the pointer, and never a newer folder than it


def test_cuda_style_tensors_load_on_the_cpu(tmp_path, monkeypatch):
    """Tensors are moved to the CPU at save and come back on the CPU: safetensors files carry no device."""
    moved = []
    real_to = torch.Tensor.to

    def to(self, *a, **k):                           # record that every saved tensor goes through .to("cpu")
        if a and a[0] == "cpu":
            moved.append(self.shape)
        return real_to(self, *a, **k)

    monkeypatch.setattr(torch.Tensor, "to", to)
    save_checkpoint(tmp_path, 1, {"loss": {"w": torch.ones(2, 2)}, "b": torch.zeros(3)})
    monkeypatch.setattr(torch.Tensor, "to", real_to)
    assert sorted(moved) == [torch.Size([2, 2]), torch.Size([3])]
    state, _ = load_checkpoint(tmp_path)
    assert state["loss"]["w"].device.type == "cpu"


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_checkpoint_and_replay_load_on_the_cpu(tmp_path):
    rb = _buffer(device="cuda")
    rb.extend_episodes(_episodes(3).to("cuda"))
    folder = save_checkpoint(tmp_path, 1, {"loss": {"w": torch.ones(2, device="cuda")}},
                             extra_dirs={"replay": rb.save_to})
    state, _ = load_checkpoint(tmp_path)
    assert state["loss"]["w"].device.type == "cpu"
    cpu = _buffer()
    cpu.load_from(folder / "replay")
    assert (cpu[:].cpu() == rb[:].cpu()).all()


# -- the replay buffer: exact, incremental, across the FIFO's wrap-around --------------------------------------
def _save(rb, run: Path, step: int) -> Path:
    return save_checkpoint(run, step, {"s": step}, extra_dirs={
        "replay": lambda p: rb.save_to(p, link_from=[c / "replay" for c in list_checkpoints(run)])})


def test_replay_restores_exactly_and_samples_the_same(tmp_path):
    rb = _buffer()
    for i in range(4):                               # 8 episodes into 6 slots: wrapped
        rb.extend_episodes(_episodes(2, 2 * i))
        folder = _save(rb, tmp_path, i + 1)
    rb2 = _buffer()
    rb2.load_from(folder / "replay")
    assert len(rb2) == len(rb) == 30 and rb2.write_count == rb.write_count == 40
    assert rb2._writer._cursor == rb._writer._cursor == 10
    assert (rb2[:] == rb[:]).all()
    torch.testing.assert_close(rb2.sampler.episode_energy, rb.sampler.episode_energy, rtol=0, atol=0)
    torch.manual_seed(0)
    a = [rb.sample() for _ in range(3)]
    torch.manual_seed(0)
    b = [rb2.sample() for _ in range(3)]
    assert all((x == y).all() for x, y in zip(a, b))


def test_replay_continues_alike_after_load(tmp_path):
    torch.manual_seed(1)
    eps = [_episodes(2, 2 * i) for i in range(6)]
    rb = _buffer()
    for e in eps[:3]:
        rb.extend_episodes(e)
    rb.save_to(tmp_path)
    rb2 = _buffer()
    rb2.load_from(tmp_path)
    for e in eps[3:]:                                # past the wrap-around
        rb.extend_episodes(e)
        rb2.extend_episodes(e)
    assert (rb2[:] == rb[:]).all() and rb2.write_count == rb.write_count
    torch.manual_seed(2)
    a = rb.sample()
    torch.manual_seed(2)
    assert (rb2.sample() == a).all()


def test_replay_manifest_is_the_same_file_whatever_the_storage_s_key_order(tmp_path):
    eps = _episodes(2)
    keys = list(eps.keys(include_nested=True, leaves_only=True))
    reordered = TensorDict({}, eps.batch_size)
    for k in reversed(keys):                         # the same contents, the keys inserted the other way round
        reordered[k] = eps[k]
    files = []
    for i, batch in enumerate((eps, reordered)):
        rb = _buffer()
        rb.extend_episodes(batch)
        rb.save_to(tmp_path / str(i))
        files.append((tmp_path / str(i) / "replay.json").read_bytes())
    assert files[0] == files[1]


def test_replay_checkpoint_writes_only_the_new_chunk(tmp_path):
    rb = _buffer(capacity=6)
    sizes = []
    for i in range(5):
        rb.extend_episodes(_episodes(2, 2 * i))
        folder = _save(rb, tmp_path, i + 1)
        chunks = sorted((folder / "replay").glob("chunk-*"))
        fresh = [c for c in chunks if c.stat().st_nlink == 1]
        assert len(fresh) == 1 and fresh[0].name.startswith(f"chunk-{10 * i:012d}")      # one new chunk
        sizes.append(sum(c.stat().st_size for c in fresh))
        # the live chunks only: 3 cycles of 2 episodes fill the 6 slots, older chunks are dropped
        assert len(chunks) == min(i + 1, 3)
        verify_checkpoint(folder)
    assert len(set(sizes)) == 1                      # each checkpoint costs one cycle's rows
    # each folder is self-contained: deleting the older one breaks nothing
    for old in list_checkpoints(tmp_path)[:-1]:
        import shutil
        shutil.rmtree(old)
    rb2 = _buffer(capacity=6)
    rb2.load_from(load_checkpoint(tmp_path)[1] / "replay")
    assert (rb2[:] == rb[:]).all()


def test_replay_chunk_rewritten_when_it_cannot_be_linked(tmp_path, monkeypatch):
    rb = _buffer()
    rb.extend_episodes(_episodes(2))
    first = tmp_path / "a"
    rb.save_to(first)
    rb.extend_episodes(_episodes(2, 2))

    def no_link(*a):
        raise OSError(errno.EPERM, "hard links not supported")

    monkeypatch.setattr(os, "link", no_link)
    second = tmp_path / "b"
    rb.save_to(second, link_from=[first])
    rb2 = _buffer()
    rb2.load_from(second)
    assert (rb2[:] == rb[:]).all() and all(c.stat().st_nlink == 1 for c in second.glob("chunk-*"))


def test_damaged_replay_is_caught(tmp_path):
    rb = _buffer()
    rb.extend_episodes(_episodes(2))
    _save(rb, tmp_path, 1)
    rb.extend_episodes(_episodes(2, 2))
    folder = _save(rb, tmp_path, 2)
    new = [c for c in (folder / "replay").glob("chunk-*") if c.stat().st_nlink == 1][0]
    os.chmod(new, 0o644)
    new.write_bytes(new.read_bytes()[:-8])
    with pytest.warns(CheckpointWarning, match=f"latest-000002/replay/{new.name}: .* bytes"):
        _, used = load_checkpoint(tmp_path)
    assert used.name == "latest-000001"
    (used / "replay" / "replay.json").unlink()       # without a manifest check: load_from names the file
    with pytest.raises(ValueError, match="replay.json is missing"):
        _buffer().load_from(used / "replay")
    with pytest.raises(ValueError, match="horizon"):
        HindsightReplayBuffer(goal_reward(), horizon=T + 1, capacity_episodes=6).load_from(folder / "replay")


# -- the encoder file ------------------------------------------------------------------------------------------
def test_corrupt_encoder_file_is_one_clear_error(tmp_path):
    from bbhgg.perception import BboxEncoder, load_bbox_encoder
    from bbhgg.perception._io import digest_path, save_atomic
    from bbhgg.perception.bbox_encoder import SMALL_BBOX
    from bbhgg.perception.shipped import SHIPPED_ENCODER, SHIPPED_ENCODER_SHA256
    from bbhgg.serialization import sha256_of

    assert sha256_of(SHIPPED_ENCODER) == SHIPPED_ENCODER_SHA256
    load_bbox_encoder(SHIPPED_ENCODER)
    enc = BboxEncoder(SMALL_BBOX)
    path = save_atomic({"config": SMALL_BBOX.to_dict(), "model": enc.state_dict()}, tmp_path / "bbox_encoder.pt")
    assert digest_path(path).read_text().split() == [sha256_of(path), "bbox_encoder.pt"]
    load_bbox_encoder(path)
    data = bytearray(path.read_bytes())
    data[-4000:-3984] = bytes(16)                   # 16 bytes of the weights
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="does not match its SHA-256"):
        load_bbox_encoder(path)
    copy = tmp_path / "pkg" / "bbox_encoder.pt"     # the shipped asset, damaged in place, is checked against the package
    copy.parent.mkdir()
    copy.write_bytes(SHIPPED_ENCODER.read_bytes()[:-16] + bytes(16))
    import bbhgg.perception.shipped as shipped

    old = shipped.SHIPPED_ENCODER
    shipped.SHIPPED_ENCODER = copy
    try:
        with pytest.raises(ValueError, match="package's record"):
            load_bbox_encoder(copy)
    finally:
        shipped.SHIPPED_ENCODER = old
