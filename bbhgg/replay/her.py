"""Hindsight replay on TorchRL's :class:`~torchrl.data.HERReplayBuffer`, fixed, and fed whole episodes."""
from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from safetensors.torch import load as _st_load
from safetensors.torch import save as _st_save
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import HERReplayBuffer, LazyTensorStorage
from torchrl.data.replay_buffers.samplers import RandomSampler

from bbhgg.replay.energy import EnergySampler, trajectory_energy
from bbhgg.serialization import write_bytes_synced

_REPLAY_META = "replay.json"
_REPLAY_FORMAT = "bbhgg-replay-1"

__all__ = ["HindsightReplayBuffer", "goal_reward"]


def goal_reward(distance_threshold: float = 0.05) -> Callable[[TensorDictBase], torch.Tensor]:
    """The sparse goal reward ``0`` within ``distance_threshold`` of the goal, ``-1`` otherwise, as a HER ``reward_fn``.

    It reads ``("next", "achieved_goal")`` and ``("next", "desired_goal")`` of the (relabelled) transition.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"next": {"achieved_goal": torch.zeros(2, 3),
        ...                           "desired_goal": torch.tensor([[0.01, 0, 0], [0.1, 0, 0]])}}, [2])
        >>> goal_reward()(td)
        tensor([[ 0.],
                [-1.]])
    """

    def reward_fn(td: TensorDictBase) -> torch.Tensor:
        d = (td["next", "achieved_goal"] - td["next", "desired_goal"]).norm(dim=-1, keepdim=True)
        return (d < distance_threshold).to(torch.float32) - 1.0

    return reward_fn


class HindsightReplayBuffer(HERReplayBuffer):
    """HER replay ("future" on ``ag_{t+1..T}``) over whole episodes, with optional energy-based prioritisation.

    A thin subclass of TorchRL 0.14.1's :class:`~torchrl.data.HERReplayBuffer` that fixes what breaks there:

    * **wrap-around crash**: the parent keys its episode cache on a tuple holding the storage's cursor
      *tensor*, and comparing that tuple raises ``Boolean value of Tensor ... is ambiguous`` on the first
      sample after the storage wraps. Here the key is ``(len(storage), write count)``;
    * **interleaved episodes**: the parent finds episodes from done flags in storage order, so rows must be
      stored episode by episode. :meth:`extend_episodes` takes ``[n_episodes, T]`` batches (a collector's
      ``[n_envs, T]`` output), checks that each row is one whole episode, and writes them contiguously;
    * **speed**: the goal rows are read as one column (the parent fetches whole transitions for them);
    * **goal offset**: goals are drawn from ``("next", "achieved_goal")`` of a step ``t' in [t, T-1]``, i.e.
      from ``ag_{t+1..T}`` as in the original code (the parent's default key would also allow ``ag_t``).

    The reward of relabelled rows is recomputed by ``reward_fn`` on the whole transition, so a stored
    ``("next", "collision")`` flag survives relabelling. 80 % of each batch is relabelled (the parent relabels
    the first ``her_ratio`` share of the rows; the original drew a Bernoulli per row).

    Args:
        reward_fn: ``td -> reward [B, 1]`` for relabelled transitions, e.g. :func:`goal_reward`.

    Keyword Args:
        capacity_episodes (int): episodes kept (FIFO). Defaults to 10 000.
        horizon (int): the fixed episode length T.
        energy (bool): energy-based episode prioritisation (:class:`EnergySampler`). Defaults to True.
        energy_delta_t (float): the time step of the energy's velocity term. Defaults to 0.04.
        energy_uniform (float): share of uniform episode sampling mixed into the energy's
            (:class:`EnergySampler` ``uniform``). Defaults to 0 (the original).
        her_ratio (float): share of relabelled rows. Defaults to 0.8.
        batch_size (int): default sample size. Defaults to 256.
        device: storage device. Defaults to "cpu".
        recompute (str): whose reward ``reward_fn`` recomputes: ``"relabelled"`` rows only (TorchRL's
            behaviour; the others keep the stored reward) or ``"all"`` rows of a batch, so a change of the
            reward (e.g. a collision penalty switched on during training) reaches every sampled transition.
            Defaults to ``"relabelled"``.

    Examples:
        >>> from tensordict import TensorDict
        >>> T = 5
        >>> ep = TensorDict({
        ...     "observation": torch.randn(2, T, 4), "desired_goal": torch.zeros(2, T, 3),
        ...     "achieved_goal": torch.randn(2, T, 3), "action": torch.randn(2, T, 4),
        ...     "next": {"observation": torch.randn(2, T, 4), "desired_goal": torch.zeros(2, T, 3),
        ...              "achieved_goal": torch.randn(2, T, 3), "reward": -torch.ones(2, T, 1),
        ...              "done": torch.arange(T).eq(T - 1).expand(2, T)[..., None],
        ...              "truncated": torch.arange(T).eq(T - 1).expand(2, T)[..., None]}}, [2, T])
        >>> rb = HindsightReplayBuffer(goal_reward(), capacity_episodes=4, horizon=T, energy=False, batch_size=8)
        >>> rb.extend_episodes(ep).shape
        torch.Size([10])
        >>> rb.sample()["next", "reward"].shape
        torch.Size([8, 1])
    """

    def __init__(self, reward_fn: Callable[[TensorDictBase], torch.Tensor], *, horizon: int,
                 capacity_episodes: int = 10_000, energy: bool = True, energy_delta_t: float = 0.04,
                 energy_uniform: float = 0.0, her_ratio: float = 0.8, batch_size: int = 256,
                 device: str | torch.device = "cpu", recompute: str = "relabelled") -> None:
        if horizon <= 0 or capacity_episodes <= 0:
            raise ValueError("horizon and capacity_episodes must be positive")
        if energy_uniform and not energy:
            raise ValueError("energy_uniform mixes into the energy sampling: it needs energy=True")
        if recompute not in ("relabelled", "all"):
            raise ValueError(f"recompute must be 'relabelled' or 'all', got {recompute!r}")
        self.recompute = recompute
        capacity = capacity_episodes * horizon
        sampler = EnergySampler(horizon, capacity_episodes, uniform=energy_uniform) if energy else RandomSampler()
        super().__init__(reward_fn, her_ratio=her_ratio, strategy="future", goal_key="desired_goal",
                         achieved_goal_key=("next", "achieved_goal"), sampler=sampler,
                         storage=LazyTensorStorage(capacity, device=device), batch_size=batch_size)
        self.horizon = int(horizon)
        self.capacity_episodes = int(capacity_episodes)
        self.energy = bool(energy)
        self.energy_delta_t = float(energy_delta_t)
        self._whole_episodes = True         # every row written by extend_episodes: aligned episodes (fast sample)
        self._in_extend_episodes = False
        self._leaf_cache = None
        self._chunks: list[dict] = []       # the chunk files of the stored rows (save_to / load_from)
        self._saved_until = 0               # write index up to which rows are in chunk files

    # -- the fix of the wrap-around crash -------------------------------------------------------------------
    def _storage_cache_key(self, storage) -> tuple:
        return (len(storage), int(self.write_count))

    def extend(self, data, *args, **kwargs):
        """TorchRL's ``extend``. Rows written here directly (not as whole episodes through :meth:`extend_episodes`)
        switch :meth:`sample` to the parent's episode search from the done flags for the buffer's lifetime."""
        if not self._in_extend_episodes:
            self._whole_episodes = False
        return super().extend(data, *args, **kwargs)

    def _sample(self, batch_size: int):
        """HER "future" relabelling of a sampled batch (see the class docstring).

        While every row came in through :meth:`extend_episodes`, episodes of ``horizon`` rows lie aligned in the
        storage, so a row's episode is ``idx // horizon`` and the batch is gathered leaf by leaf: the same
        indices, random draws and values as the parent's path (:meth:`_sample_generic`), at a fraction of its
        cost (that path searches the episode ends and gathers through the generic TensorDict indexing)."""
        aligned = self._whole_episodes and self._storage.ndim == 1 and len(self._storage) > 0
        leaves = self._leaves if aligned else None
        if leaves is None or (self._transform is not None and len(self._transform)):
            return self._sample_generic(batch_size)
        with self._replay_lock, self._write_lock:
            index, info = self._sampler.sample(self._storage, batch_size)
            info["index"] = index
            rows = {key: leaf.index_select(0, index) for key, leaf in leaves}   # this batch's own copies
            n_her = int(index.shape[0] * self.her_ratio)
            if n_her:
                her_idx = index[:n_her]
                span = (self.horizon - 1 - her_idx % self.horizon).float()       # rows left in the episode
                offsets = (torch.rand(n_her, device=her_idx.device) * (span + 1)).long().clamp(max=span.long())
                goals = self._storage._storage.get(self.achieved_goal_key)[her_idx + offsets]
                for key in (self.goal_key, self._next_key(self.goal_key)):
                    if _key(key) in rows:
                        rows[_key(key)][:n_her] = goals
        td = _nested(rows, index.shape, self._storage._storage.device)
        if n_her or self.recompute == "all":
            reward = self.reward_fn(td)           # row by row: the relabelled rows' own, or every row's
            if self.recompute == "all":
                rows[_key(self.reward_key)].copy_(reward)
            else:
                rows[_key(self.reward_key)][:n_her] = reward[:n_her]
        return self._collate_fn(td), info

    @property
    def _leaves(self):
        """The storage's leaves ``[(key tuple, tensor)]``, cached while the storage keeps its tensors."""
        store = self._storage._storage
        if not is_tensor_collection(store):
            return None
        ident = id(store)
        if self._leaf_cache is None or self._leaf_cache[0] != ident:
            leaves = [((k,) if isinstance(k, str) else tuple(k), v)
                      for k, v in store.items(include_nested=True, leaves_only=True)]
            if not all(isinstance(v, torch.Tensor) for _, v in leaves):
                return None
            self._leaf_cache = (ident, leaves)
        return self._leaf_cache[1]

    def _sample_generic(self, batch_size: int):
        """The parent's relabelling (episodes found from the done flags), reading only the goal column for the
        goal rows (the parent fetches whole transitions for them)."""
        self._validate_storage_keys()
        data, info = super(HERReplayBuffer, self)._sample(batch_size)
        idx = info["index"]
        idx = torch.as_tensor(idx[0] if isinstance(idx, tuple) else idx)
        episode_ends = self._get_episode_ends(self._storage)
        n_her = int(idx.shape[0] * self.her_ratio)
        if len(episode_ends) == 0 or n_her == 0:
            if self.recompute == "all" and len(episode_ends):
                with data.unlock_():
                    data.set_(self.reward_key, self.reward_fn(data))
            return data, info
        storage_idx = idx[:n_her]
        ep_starts, ep_ends = self._get_episode_range(storage_idx, episode_ends)
        src = self._sample_goal_indices(storage_idx, ep_starts, ep_ends, len(self._storage))
        goals = self._storage._storage.get(self.achieved_goal_key)[src]
        her = data[:n_her]
        with data.unlock_():
            her.set_(self.goal_key, goals)
            if her.get(self._next_key(self.goal_key), None) is not None:
                her.set_(self._next_key(self.goal_key), goals)
            if self.recompute == "all":
                data.set_(self.reward_key, self.reward_fn(data))
            else:
                her.set_(self.reward_key, self.reward_fn(her))
        return data, info

    @property
    def n_episodes(self) -> int:
        return len(self) // self.horizon

    def extend_episodes(self, episodes: TensorDictBase) -> torch.Tensor:
        """Store ``[n_episodes, T]`` whole episodes; returns the storage indices written.

        Raises:
            ValueError: if the batch is not ``[n, T]``, or a row is not one whole episode (done only at its
                last step).
        """
        if episodes.batch_dims != 2 or episodes.shape[1] != self.horizon:
            raise ValueError(f"expected [n_episodes, {self.horizon}] episodes, got {tuple(episodes.shape)}")
        done = episodes["next", "done"].reshape(episodes.shape)
        if not bool(done[:, -1].all()) or bool(done[:, :-1].any()):
            raise ValueError("each row must be one whole episode: done at its last step and only there")
        self._in_extend_episodes = True
        try:
            index = self.extend(episodes.reshape(-1))
        finally:
            self._in_extend_episodes = False
        if self.energy:
            ag = torch.cat([episodes["achieved_goal"][:, :1], episodes["next", "achieved_goal"]], dim=1)
            e = trajectory_energy(ag.double(), delta_t=self.energy_delta_t).to(torch.float32)
            self.update_priority(index, e.repeat_interleave(self.horizon))
        return index

    # -- pickle-free, incremental checkpoints -----------------------------------------------------------------
    def _rows(self, start: int, stop: int) -> dict[str, torch.Tensor]:
        """The stored rows of write indices ``start .. stop - 1`` as ``{"a/b": tensor}`` on the CPU."""
        capacity = self._storage.max_size
        first, last = start % capacity, (stop - 1) % capacity + 1
        # slices of the storage (views, no gather), two where the rows wrap round its end; safetensors copies them
        parts = [(first, last)] if first < last else [(first, capacity), (0, last)]
        out = {}
        for key, value in self._storage._storage.items(include_nested=True, leaves_only=True):
            key = (key,) if isinstance(key, str) else key
            if any("/" in k for k in key):
                raise ValueError(f"replay key {key} has a '/': it cannot be saved")
            pieces = [value[a:b] for a, b in parts]
            rows = pieces[0] if len(pieces) == 1 else torch.cat(pieces)
            out["/".join(key)] = rows.detach().to("cpu").contiguous()
        return out

    def save_to(self, path: str | Path, *, link_from: Iterable[str | Path] = ()) -> dict[str, str]:
        """Save the stored rows, the writer's cursor and write count and the sampler's energies to the folder ``path``.

        No pickle: the rows are in immutable ``safetensors`` chunk files named by their first write index and row
        count (``chunk-<start>-<rows>.safetensors``), the rest in ``replay.json`` (and ``sampler.safetensors``, the
        episode energies). Only the rows written since the last save go to a new chunk; the chunks of older rows
        still stored are hard-linked from ``link_from`` (the replay folders of earlier checkpoints), so a
        checkpoint costs the new rows and each checkpoint folder stays self-contained (deleting one never breaks
        another). A chunk that cannot be linked is written again from the stored rows. Rows the FIFO overwrote
        are skipped at load (a chunk's ``start`` says which write indices it holds).

        Args:
            path: the folder to write (created).

        Keyword Args:
            link_from (iterable of paths): folders to hard-link existing chunk files from.

        Returns:
            ``{file name: SHA-256}`` of every file written or linked (for a checkpoint manifest).

        Examples:
            >>> import tempfile
            >>> from tensordict import TensorDict
            >>> T = 2
            >>> ep = TensorDict({"achieved_goal": torch.zeros(3, T, 3), "desired_goal": torch.zeros(3, T, 3),
            ...                  "next": {"achieved_goal": torch.rand(3, T, 3), "desired_goal": torch.zeros(3, T, 3),
            ...                           "reward": torch.zeros(3, T, 1), "done": torch.tensor([False, True]).expand(3, T)[..., None]}}, [3, T])
            >>> rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, batch_size=4)
            >>> _ = rb.extend_episodes(ep)
            >>> first = Path(tempfile.mkdtemp())
            >>> sorted(rb.save_to(first))
            ['chunk-000000000000-00000006.safetensors', 'replay.json', 'sampler.safetensors']
            >>> _ = rb.extend_episodes(ep)      # 6 more rows: the FIFO of 8 drops the first 4
            >>> second = Path(tempfile.mkdtemp())
            >>> sorted(rb.save_to(second, link_from=[first]))[:2]      # the first chunk linked, one new chunk
            ['chunk-000000000000-00000006.safetensors', 'chunk-000000000006-00000006.safetensors']
            >>> rb2 = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=4, batch_size=4)
            >>> rb2.load_from(second)
            >>> bool((rb2[:] == rb[:]).all()), rb2.write_count, len(rb2)
            (True, 12, 8)
        """
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        written = int(self.write_count)
        n = len(self)
        first_live = written - n
        digests: dict[str, str] = {}
        chunks = []
        sources = [Path(p) for p in link_from]
        for c in self._chunks:
            if c["start"] + c["rows"] <= first_live:
                continue                    # all its rows overwritten
            target = path / c["file"]
            for src in sources:
                f = src / c["file"]
                if f.is_file() and not f.is_symlink() and f.stat().st_size == c["size"]:
                    try:
                        os.link(f, target)
                        break
                    except OSError:         # no hard links here (another file system, EPERM): write it again
                        target.unlink(missing_ok=True)
            if target.exists():
                chunks.append(c)
            else:                           # its live rows from the storage, as a chunk of their own
                start = max(c["start"], first_live)
                chunks.append(self._write_chunk(path, start, c["start"] + c["rows"]))
        new_start = max(self._saved_until, first_live)
        if written > new_start:
            chunks.append(self._write_chunk(path, new_start, written))
        for c in chunks:
            digests[c["file"]] = c["sha256"]
        keys = []
        if self._storage.initialized:
            for key, value in self._storage._storage.items(include_nested=True, leaves_only=True):
                key = (key,) if isinstance(key, str) else key
                keys.append({"key": "/".join(key), "dtype": str(value.dtype).replace("torch.", ""),
                             "shape": list(value.shape[1:])})
            keys.sort(key=lambda k: k["key"])   # the same file for the same contents, whatever the storage's order
        meta = {"format": _REPLAY_FORMAT, "horizon": self.horizon, "capacity_rows": int(self._storage.max_size),
                "capacity_episodes": self.capacity_episodes, "write_count": written, "len": n,
                "whole_episodes": self._whole_episodes,
                "cursor": int(self._writer._cursor), "keys": keys, "chunks": chunks,
                "sampler": "energy" if isinstance(self._sampler, EnergySampler) else "random"}
        if isinstance(self._sampler, EnergySampler):
            digests["sampler.safetensors"] = write_bytes_synced(
                path / "sampler.safetensors", _st_save({"episode_energy": self._sampler.episode_energy.clone()}))
        digests[_REPLAY_META] = write_bytes_synced(path / _REPLAY_META, json.dumps(meta, indent=1).encode())
        self._chunks, self._saved_until = chunks, written
        return digests

    def _write_chunk(self, path: Path, start: int, stop: int) -> dict:
        name = f"chunk-{start:012d}-{stop - start:08d}.safetensors"
        data = _st_save(self._rows(start, stop))
        sha = write_bytes_synced(path / name, data)
        os.chmod(path / name, 0o444)        # immutable: shared by hard links between checkpoints
        return {"file": name, "start": start, "rows": stop - start, "sha256": sha, "size": len(data)}

    def load_from(self, path: str | Path, *, verify: bool = True) -> None:
        """Restore exactly what :meth:`save_to` saved: the stored rows at their slots, the writer's cursor and
        write count, the sampler's energies (a resumed run then samples what an uninterrupted one samples).

        Nothing is unpickled: ``replay.json`` is JSON, the rest ``safetensors``, loaded on the CPU and moved to the
        storage's device.

        Args:
            path: a folder :meth:`save_to` wrote.

        Keyword Args:
            verify (bool): check each chunk's SHA-256 against ``replay.json`` (skip it where a checkpoint manifest
                was checked already). Defaults to True.

        Raises:
            ValueError: a missing, unparsable or inconsistent file (named), or a buffer of another horizon or
                capacity.
        """
        path = Path(path)
        try:
            meta = json.loads((path / _REPLAY_META).read_bytes())
            if meta.get("format") != _REPLAY_FORMAT:
                raise ValueError(f"not a {_REPLAY_FORMAT} file")
            written, n, chunks = int(meta["write_count"]), int(meta["len"]), list(meta["chunks"])
            horizon, capacity = int(meta["horizon"]), int(meta["capacity_rows"])
            keys = {k["key"]: (k["dtype"], list(k["shape"])) for k in meta["keys"]}
        except FileNotFoundError:
            raise ValueError(f"{path}: {_REPLAY_META} is missing") from None
        except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as e:
            raise ValueError(f"{path / _REPLAY_META} is unparsable: {type(e).__name__}: {e}") from None
        if horizon != self.horizon or capacity != self._storage.max_size:
            raise ValueError(f"{path}: a buffer of horizon {horizon} and {capacity} rows, this one has "
                             f"{self.horizon} and {self._storage.max_size}")
        if n != min(written, capacity) or int(meta["cursor"]) != written % capacity:
            raise ValueError(f"{path / _REPLAY_META}: len {n} / cursor {meta['cursor']} do not follow from "
                             f"write_count {written} and {capacity} rows")
        first_live = written - n
        chunks.sort(key=lambda c: int(c["start"]))
        covered = first_live
        for c in chunks:                    # the chunks' live parts tile [first_live, written) exactly
            start, stop = int(c["start"]), int(c["start"]) + int(c["rows"])
            if stop <= first_live or max(start, first_live) != covered or stop > written:
                raise ValueError(f"{path / _REPLAY_META}: chunk {c.get('file')} does not continue the rows "
                                 f"({start}..{stop}, expected from {covered})")
            covered = stop
        if covered != written:
            raise ValueError(f"{path / _REPLAY_META}: the chunks hold rows up to {covered}, not {written}")
        self.empty()
        device = self._storage.device if self._storage.device != "auto" else "cpu"
        for c in chunks:
            f = path / c["file"]
            try:
                data = f.read_bytes()
            except FileNotFoundError:
                raise ValueError(f"{path}: chunk {c['file']} is missing") from None
            if verify and _sha(data) != c["sha256"]:
                raise ValueError(f"{f}: SHA-256 differs from {_REPLAY_META}'s (corrupt or changed)")
            try:
                tensors = _st_load(data)
            except Exception as e:  # noqa: BLE001 - safetensors' own error types
                raise ValueError(f"{f} is unparsable: {type(e).__name__}: {e}") from None
            start, rows = int(c["start"]), int(c["rows"])
            got = {k: (str(v.dtype).replace("torch.", ""), list(v.shape)) for k, v in tensors.items()}
            want = {k: (d, [rows, *s]) for k, (d, s) in keys.items()}
            if got != want:
                raise ValueError(f"{f}: its tensors {got} are not the buffer's keys {want}")
            skip = max(0, first_live - start)
            td = TensorDict({tuple(k.split("/")): v[skip:] for k, v in tensors.items()}, [rows - skip])
            slots = torch.arange(start + skip, start + rows) % capacity
            self._storage.set(slots, td.to(device), set_cursor=False)
        self._storage._len = n
        if n:
            self._storage._set_last_cursor((written - 1) % capacity)
        self._writer._cursor = written % capacity
        self._writer._write_count = written
        if isinstance(self._sampler, EnergySampler):
            if meta.get("sampler") != "energy":
                raise ValueError(f"{path}: saved with a {meta.get('sampler')} sampler, this buffer uses energy")
            try:
                energy = _st_load((path / "sampler.safetensors").read_bytes())["episode_energy"]
            except Exception as e:  # noqa: BLE001
                raise ValueError(f"{path / 'sampler.safetensors'} is missing or unparsable: {e}") from None
            if energy.shape != self._sampler.episode_energy.shape or energy.dtype != torch.float64:
                raise ValueError(f"{path / 'sampler.safetensors'}: energies of shape {tuple(energy.shape)}, "
                                 f"expected {tuple(self._sampler.episode_energy.shape)}")
            self._sampler.load_state_dict({"episode_energy": energy})
        self._episode_ends_cache = None
        self._last_cache_key = (-1, None, False)
        self._whole_episodes = meta.get("whole_episodes") is True   # older saves: the generic episode search
        self._leaf_cache = None
        self._chunks = [{k: c[k] for k in ("file", "start", "rows", "sha256", "size")} for c in chunks]
        self._saved_until = written


def _key(key) -> tuple:
    return (key,) if isinstance(key, str) else tuple(key)


def _nested(rows: dict[tuple, torch.Tensor], batch_size, device) -> TensorDict:
    """A TensorDict over ``{key tuple: tensor}`` without copies or checks (the storage's own layout)."""
    tree: dict = {}
    for key, value in rows.items():
        node = tree
        for k in key[:-1]:
            node = node.setdefault(k, {})
        node[key[-1]] = value

    def build(node):
        return TensorDict._new_unsafe({k: build(v) if isinstance(v, dict) else v for k, v in node.items()},
                                      batch_size=batch_size, device=device)

    return build(tree)


def _sha(data: bytes) -> str:
    import hashlib

    return hashlib.sha256(data).hexdigest()

