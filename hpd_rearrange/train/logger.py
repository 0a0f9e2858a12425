"""Training logs: tqdm progress, TensorBoard scalars, a JSON history and the success-curve PNG.

Only rank 0 logs. "Recent success" of a task is the success rate over its last
`log.success_window` finished episodes; it is what the progress bar, the history and the
per-task success curves (success_curves.png) show.
"""

from __future__ import annotations

import io
import json
from collections import deque
from pathlib import Path

from tqdm import tqdm

from ..algos.rollout import TrainingEpisode
from ..io_utils import atomic_write_bytes, atomic_write_text
from .config import LogConfig


def episode_stat_means(by_task: dict[int, list[TrainingEpisode]], task_names: tuple[str, ...]
                       ) -> dict[str, dict[str, float]]:
    """{task: {stat: mean over its episodes}} of the episodes' env-specific `stats`."""
    out: dict[str, dict[str, float]] = {}
    for t, eps in by_task.items():
        with_stats = [e.stats for e in eps if e.stats]
        if with_stats:
            keys = sorted(set().union(*with_stats))
            out[task_names[t]] = {k: sum(float(s.get(k, 0.0)) for s in with_stats) / len(with_stats) for k in keys}
    return out


class TrainLogger:
    def __init__(self, cfg: LogConfig, task_names: tuple[str, ...], active_tasks: list[int], total_steps: int,
                 enabled: bool = True):
        self.cfg = cfg
        self.task_names = task_names
        self.active = active_tasks
        self.enabled = enabled
        self.run_dir = Path(cfg.run_dir)
        self.total_steps = total_steps
        self.success = {t: deque(maxlen=cfg.success_window) for t in active_tasks}
        self.returns = {t: deque(maxlen=cfg.success_window) for t in active_tasks}
        self.history: list[dict] = []
        self.writer = None
        self.bar = None

    def start(self, step: int) -> None:
        if not self.enabled:
            return
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.cfg.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=step if step else None)
        self.bar = tqdm(total=self.total_steps, initial=step, unit="step", dynamic_ncols=True,
                        disable=not self.cfg.progress, desc="train")

    # ------------------------------------------------------------------ state (for resume)
    def state_dict(self) -> dict:
        return {"success": {t: list(d) for t, d in self.success.items()},
                "returns": {t: list(d) for t, d in self.returns.items()}, "history": self.history}

    def load_state_dict(self, state: dict) -> None:
        for t, values in state["success"].items():
            self.success.setdefault(t, deque(maxlen=self.cfg.success_window)).extend(values)
        for t, values in state["returns"].items():
            self.returns.setdefault(t, deque(maxlen=self.cfg.success_window)).extend(values)
        self.history = list(state["history"])

    # ------------------------------------------------------------------ per update
    def recent_success(self) -> dict[str, float | None]:
        return {self.task_names[t]: (sum(d) / len(d) if d else None) for t, d in self.success.items()}

    def log_update(self, step: int, update: int, episodes: list[TrainingEpisode], metrics: dict[str, float],
                   steps_per_s: float) -> None:
        by_task: dict[int, list[TrainingEpisode]] = {}
        for ep in episodes:
            by_task.setdefault(ep.task, []).append(ep)
            self.success.setdefault(ep.task, deque(maxlen=self.cfg.success_window)).append(float(ep.success))
            self.returns.setdefault(ep.task, deque(maxlen=self.cfg.success_window)).append(ep.ret)
        recent = self.recent_success()
        entry = {"step": step, "update": update, "steps_per_s": steps_per_s,
                 "success": recent,
                 "return": {self.task_names[t]: (sum(d) / len(d) if d else None) for t, d in self.returns.items()}}
        stats = episode_stat_means(by_task, self.task_names)
        if stats:
            entry["episode_stats"] = stats  # means over the episodes finished since the last update
        self.history.append(entry)
        if not self.enabled:
            return
        if self.writer is not None:
            w = self.writer
            for name, value in metrics.items():
                w.add_scalar(name if "/" in name else f"train/{name}", value, step)
            w.add_scalar("perf/steps_per_s", steps_per_s, step)
            for t, eps in by_task.items():
                name = self.task_names[t]
                w.add_scalar(f"episode/{name}/return", sum(e.ret for e in eps) / len(eps), step)
                w.add_scalar(f"episode/{name}/success", sum(e.success for e in eps) / len(eps), step)
                w.add_scalar(f"episode/{name}/length", sum(e.length for e in eps) / len(eps), step)
                for key, value in stats.get(name, {}).items():
                    w.add_scalar(f"episode/{name}/{key}", value, step)
            for name, value in recent.items():
                if value is not None:
                    w.add_scalar(f"success_recent/{name}", value, step)
        if self.bar is not None:
            self.bar.update(step - self.bar.n)
            post = {"sps": f"{steps_per_s:.0f}"}
            post.update({name: f"{v:.2f}" for name, v in recent.items() if v is not None})
            self.bar.set_postfix(post, refresh=False)

    # ------------------------------------------------------------------ files
    def write_artifacts(self) -> None:
        if not self.enabled:
            return
        atomic_write_text(self.run_dir / "history.json", json.dumps(self.history, indent=1))
        self.plot_success(self.run_dir / "success_curves.png")

    def plot_success(self, path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        # Success beside the mean return: early in a run success is often still 0 everywhere and
        # only the returns show whether anything is being learned.
        fig, (ax, ax_ret) = plt.subplots(1, 2, figsize=(12, 4))
        for t in self.active:
            name = self.task_names[t]
            for axis, key in ((ax, "success"), (ax_ret, "return")):
                pts = [(h["step"], h[key].get(name)) for h in self.history if h[key].get(name) is not None]
                if pts:
                    axis.plot([p[0] for p in pts], [p[1] for p in pts], label=name)
        ax.set_ylabel(f"success (last {self.cfg.success_window} episodes)")
        ax.set_ylim(-0.02, 1.02)
        ax_ret.set_ylabel(f"episode return (mean of last {self.cfg.success_window})")
        for axis in (ax, ax_ret):
            axis.set_xlabel("environment steps")
            axis.grid(alpha=0.3)
            if axis.lines:
                axis.legend(loc="best")
        fig.suptitle(f"per-task success and return — {self.run_dir.name}")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(path, buf.getvalue())

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
