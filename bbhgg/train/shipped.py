"""Policy-only exports of a run's checkpoint: what acting needs, a few hundred kB, no pickle.

An export folder (:func:`export_policy`; the agents shipped with the package are in ``bbhgg/agents/<Task>/``)
holds::

    manifest.json         written last: {"format": "bbhgg-policy-1", "files": {path: {"sha256", "size"}}}
    policy.json           the run's config (task, method, network sizes), the keys the policy reads, the SHA-256
                          of the encoder and index files the run read (boxes=encoder), the source run, checkpoint
                          and cycle
    weights.json          the actor's and the input normaliser's state (bbhgg.serialization: JSON ...
    weights.safetensors   ... and safetensors, no pickle)
    PROVENANCE.md         where it comes from and the command that exported it

The critic, the target networks, the optimisers and the replay buffer are left out. :func:`load_policy` checks
every file against the manifest (a missing, changed, extra, linked or pickle file is refused with one line, as a
checkpoint's, :func:`~bbhgg.train.checkpoint.verify_checkpoint`), and the env and the policy are built through
:func:`~bbhgg.train.builder.make_task_env` and :func:`~bbhgg.train.builder.make_agent`, as a run's checkpoint
is restored (:func:`~bbhgg.train.builder.restore_run`).
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import torch
from torchrl.envs import EnvBase

from bbhgg.serialization import fsync_dir, read_state, write_bytes_synced, write_state
from bbhgg.train.builder import (check_perception_digest, make_agent, make_task_env, perception_digest, policy_keys,
                                 restore_run)
from bbhgg.train.checkpoint import CheckpointError, _check_finite, verify_checkpoint, write_manifest
from bbhgg.train.config import EXECUTION, ExperimentConfig, parse_config

__all__ = ["POLICY_FORMAT", "AGENTS_DIR", "PolicyError", "ShippedPolicy", "export_policy", "load_policy",
           "shipped_agent_dir"]

#: The manifest format of a policy export.
POLICY_FORMAT = "bbhgg-policy-1"
#: Where the package's shipped agents live: ``<AGENTS_DIR>/<Task>/``.
AGENTS_DIR = Path(__file__).resolve().parents[1] / "agents"
_FILES = ("policy.json", "weights.json", "weights.safetensors", "PROVENANCE.md")


class PolicyError(ValueError):
    """A policy export that cannot be written or used (the message is one line naming the file and why)."""


@dataclass
class ShippedPolicy:
    """A loaded policy export (:func:`load_policy`): its config, its description and its weights.

    Attributes:
        cfg: the source run's config (execution settings at their defaults).
        info: ``policy.json``: ``task``, ``method``, ``policy_keys``, ``perception``, ``source`` (``run``,
            ``checkpoint``, ``cycle``, ``tag``), ``config``.
        weights: ``{"actor": state_dict, "normalizer": state_dict}``.
        folder: the export folder.
    """

    cfg: ExperimentConfig
    info: dict
    weights: dict
    folder: Path

    @property
    def source(self) -> str:
        """``<run> <checkpoint> (cycle <n>)``: where the weights come from."""
        s = self.info["source"]
        return f"{s['run']} {s['checkpoint']} (cycle {s['cycle']})"

    def make_env(self, n_envs: int, seed: int, **kwargs) -> EnvBase:
        """The task env the policy was trained with (:func:`~bbhgg.train.builder.make_task_env`: its boxes, state
        extension and reward), ``n_envs`` simulations seeded ``seed``; ``kwargs`` go to ``make_task_env``.

        Raises:
            ValueError: the encoder or index files here are not the ones the run read
                (:func:`~bbhgg.train.builder.check_perception_digest`); FileNotFoundError: they are missing.
        """
        check_perception_digest(self.info["perception"], perception_digest(self.cfg), self.folder)
        return make_task_env(self.cfg, n_envs, seed, **kwargs)

    def make_policy(self, env: EnvBase) -> torch.nn.Module:
        """The acting policy for ``env`` (one of :meth:`make_env`'s): the input normaliser, then the actor, with
        the exported weights; it reads :attr:`info`'s ``policy_keys`` and writes ``action``.

        Raises:
            PolicyError: the weights do not fit the networks the config builds.
        """
        agent = make_agent(self.cfg, env)
        try:
            agent.actor.load_state_dict(self.weights["actor"])
            agent.normalizer.load_state_dict(self.weights["normalizer"])
        except (RuntimeError, KeyError, TypeError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise PolicyError(f"{self.folder}/weights.safetensors does not fit the config's networks: {first}") from None
        return agent.policy.eval()


def shipped_agent_dir(task: str) -> Path:
    """The folder of the agent shipped for ``task`` (it may not exist: no agent is shipped for that task yet).

    Examples:
        >>> shipped_agent_dir("FetchMovingObstacle").parts[-2:]
        ('agents', 'FetchMovingObstacle')
    """
    return AGENTS_DIR / task


def _acting_config(cfg: ExperimentConfig) -> dict:
    """The config an export keeps: without the execution settings (the run folder, the device, ...)."""
    d = cfg.to_dict()
    for k in EXECUTION:
        d.pop(k, None)
    return d


def _provenance(info: dict, command: str | None) -> str:
    s = info["source"]
    lines = [f"# {info['task']}: {info['method']} policy", "",
             "A policy-only export (`bbhgg.train.shipped.export_policy`): the actor's and the input normaliser's "
             "weights, the run's config and the SHA-256 of the perception files it read; no critic, optimiser or "
             "replay buffer.", "",
             f"- source run: `{s['run']}`", f"- checkpoint: `{s['checkpoint']}` (tag `{s['tag']}`, cycle {s['cycle']}"
             + ("" if s.get("actor", "live") == "live" else f", the {s['actor']} actor") + ")",
             f"- learner: {info['config']['learner']['name']}, seed {info['config']['seed']}",
             f"- policy inputs: {', '.join(info['policy_keys'])}"]
    if info["perception"] is not None:
        lines.append(f"- encoder SHA-256: `{info['perception']['encoder']}`; index SHA-256: "
                     f"`{info['perception']['index']}`")
    test = s.get("test")
    if test:
        lines.append(f"- the run's own test at that checkpoint (training-time episodes, not a held-out figure): "
                     f"success {test}")
    lines += ["", "Exported with:", "", "```", command or "(not recorded)", "```", ""]
    return "\n".join(lines)


def export_policy(run_dir: str | Path, tag: str, out_dir: str | Path, *, command: str | None = None,
                  overwrite: bool = False, actor: str = "tested") -> Path:
    """Write the policy of checkpoint ``tag`` of ``run_dir`` as a policy-only export in ``out_dir``.

    The checkpoint is restored as :func:`~bbhgg.train.builder.restore_run` does (one env, to size the networks;
    its perception files must be the ones the run read), and only the actor's and the normaliser's weights are
    kept. The folder is written aside and renamed into place whole.

    Args:
        run_dir: the run folder.
        tag: ``best``, ``latest``, ``reached`` or a checkpoint folder's name (``best-000092``).
        out_dir: the export folder (e.g. ``bbhgg/agents/FetchMovingObstacle``).

    Keyword Args:
        command (str, optional): the command that exported it, for ``PROVENANCE.md``.
        overwrite (bool): replace an existing export in ``out_dir``. Defaults to False.
        actor (str): which actor (:func:`~bbhgg.train.builder.restore_run`): ``"tested"`` (the one the checkpoint's
            test measured: the average of the actor for ``best_average``), ``"live"`` or ``"average"``; recorded as
            ``source["actor"]``. Defaults to ``"tested"``.

    Returns:
        ``out_dir``.

    Raises:
        PolicyError: the run cannot be restored, ``out_dir`` exists (without ``overwrite``) or is not an export,
            or a file cannot be written (one line).

    Examples:
        >>> import json, tempfile
        >>> from bbhgg.envs import make_env
        >>> from bbhgg.train.checkpoint import save_checkpoint
        >>> cfg = parse_config({"hidden": 16, "depth": 1})                      # a stand-in run folder
        >>> run = Path(tempfile.mkdtemp()); _ = (run / "config.json").write_text(json.dumps(cfg.to_dict()))
        >>> agent = make_agent(cfg, make_env("FetchPush", 1, seed=0))
        >>> _ = save_checkpoint(run, 3, {"loss": agent.loss.state_dict(), "counters": {"cycle": 3}}, tag="best")
        >>> out = export_policy(run, "best", run / "export")
        >>> sorted(p.name for p in out.iterdir())
        ['PROVENANCE.md', 'manifest.json', 'policy.json', 'weights.json', 'weights.safetensors']
        >>> shipped = load_policy(out)
        >>> shipped.info["source"]["checkpoint"], shipped.info["policy_keys"]
        ('best-000003', ['observation', 'desired_goal'])
        >>> env = shipped.make_env(2, seed=1)
        >>> shipped.make_policy(env)(env.reset())["action"].shape
        torch.Size([2, 4])
    """
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if out_dir.exists() or out_dir.is_symlink():
        if not overwrite:
            raise PolicyError(f"{out_dir} exists; give overwrite=true to replace the export there")
        if out_dir.is_symlink() or not out_dir.is_dir() or not (out_dir / "manifest.json").is_file():
            raise PolicyError(f"{out_dir} is not a policy export (no manifest.json); not replaced")
    if not run_dir.is_dir():
        raise PolicyError(f"no run folder {run_dir}")
    try:
        run = restore_run(run_dir, tag, n_envs=1, seed=0, actor=actor)
    except (ValueError, CheckpointError, FileNotFoundError) as e:
        raise PolicyError(f"cannot export {run_dir}: " + "; ".join(
            line.strip() for line in str(e).splitlines() if line.strip())) from None
    try:
        cfg, state = run.cfg, run.state
        saved_digest = state.get("perception")
        if cfg.method.boxes == "encoder" and saved_digest is None:
            raise PolicyError(f"{run.folder} predates the perception digest: which encoder and index files it read "
                              f"cannot be recorded; not exported")
        test = state.get("test") or {}
        info = {"format": POLICY_FORMAT, "task": cfg.task.name, "method": cfg.method.name,
                "policy_keys": policy_keys(cfg), "action_dim": int(run.env.action_spec.shape[-1]),
                "perception": saved_digest,
                "source": {"run": str(cfg.run_dir), "checkpoint": run.folder.name, "tag": tag, "actor": run.actor,
                           "cycle": int(state["counters"]["cycle"]),
                           "test": test.get("success") if isinstance(test, dict) else None},
                "config": _acting_config(cfg)}
        weights = {"actor": run.agent.actor.state_dict(), "normalizer": run.agent.normalizer.state_dict()}
    finally:
        run.env.close()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_dir.with_name(f".tmp-{out_dir.name}-{os.getpid()}")
    old = out_dir.with_name(f".old-{out_dir.name}-{os.getpid()}")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        known = write_state(tmp, weights, name="weights")
        known["policy.json"] = write_bytes_synced(tmp / "policy.json", json.dumps(info, indent=1).encode())
        known["PROVENANCE.md"] = write_bytes_synced(tmp / "PROVENANCE.md", _provenance(info, command).encode())
        write_manifest(tmp, {"format": POLICY_FORMAT}, known)
        if out_dir.exists():
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        fsync_dir(out_dir.parent)
    except (OSError, CheckpointError) as e:
        raise PolicyError(f"cannot write the export {out_dir}: {e}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return out_dir


def _read_info(folder: Path) -> dict:
    try:
        info = json.loads((folder / "policy.json").read_bytes())
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise PolicyError(f"{folder}/policy.json is unreadable: {e}") from None
    need = {"format", "task", "method", "policy_keys", "perception", "source", "config"}
    if not isinstance(info, dict) or info.get("format") != POLICY_FORMAT or not need <= set(info):
        raise PolicyError(f"{folder}/policy.json is not a {POLICY_FORMAT} description")
    return info


def load_policy(path: str | Path) -> ShippedPolicy:
    """Read a policy export (:func:`export_policy`), checking every file against its manifest.

    Nothing is unpickled; the weights must be finite and the config valid. The perception files are checked when
    the env is built (:meth:`ShippedPolicy.make_env`).

    Args:
        path: the export folder.

    Returns:
        The :class:`ShippedPolicy`.

    Raises:
        PolicyError: no such folder, a missing, damaged, extra, linked or pickle file, or an invalid description
            (one line naming the file).

    Examples:
        >>> load_policy("no/such/folder")
        Traceback (most recent call last):
        ...
        bbhgg.train.shipped.PolicyError: no policy export at no/such/folder
    """
    folder = Path(path)
    if not folder.exists() and not folder.is_symlink():
        raise PolicyError(f"no policy export at {folder}")
    try:
        manifest = verify_checkpoint(folder, fmt=POLICY_FORMAT)
    except CheckpointError as e:
        raise PolicyError(f"policy export {folder} refused: {e}") from None
    if set(manifest["files"]) != set(_FILES):
        raise PolicyError(f"policy export {folder} refused: its manifest lists {sorted(manifest['files'])}, not "
                          f"{sorted(_FILES)}")
    info = _read_info(folder)
    try:
        weights = read_state(folder, name="weights")
        if not isinstance(weights, dict) or set(weights) != {"actor", "normalizer"}:
            raise ValueError("not an actor and normaliser state")
        _check_finite(weights, ("actor", "normalizer"))
    except (ValueError, OSError, CheckpointError) as e:
        raise PolicyError(f"{folder}/weights: {e}") from None
    try:
        cfg = parse_config(info["config"])
    except ValueError as e:
        raise PolicyError(f"{folder}/policy.json holds an invalid config: {e}") from None
    if policy_keys(cfg) != info["policy_keys"] or cfg.task.name != info["task"]:
        raise PolicyError(f"{folder}/policy.json: its policy_keys / task disagree with its config")
    return ShippedPolicy(cfg, info, weights, folder)
