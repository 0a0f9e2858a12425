"""Per-task reward scaling by the running standard deviation of the discounted return.

Task rewards differ in scale (a 300-step pick pays ~+15 at best, a 1500-step main episode pays
up to ~+25 and ~−8 of slack), and PPO's value clip (0.2) and learning rate assume values of order
one. Each task's rewards are divided by the running std of that task's discounted return
(`ret ← γ·ret + r`, reset at episode ends), the scheme of Engstrom et al. 2020 ("reward scaling")
as SB3's VecNormalize does it, but per task. Returns are not centred (a constant shift would
change what an episode end is worth). Value targets and bootstraps are in the scaled units.
"""

from __future__ import annotations

import torch


class RewardScaler:
    def __init__(self, task_ids: torch.Tensor, num_tasks: int, gamma: torch.Tensor, enabled: bool = True,
                 eps: float = 1e-8):
        self.task_ids = task_ids
        self.num_tasks = num_tasks
        self.gamma = gamma
        self.enabled = enabled
        self.eps = eps
        dev = task_ids.device
        # The slots of each task present (fixed for the env's life).
        self._rows = [(t, task_ids == t) for t in torch.unique(task_ids).tolist()]
        self.ret = torch.zeros(task_ids.numel(), dtype=torch.float64, device=dev)
        self.count = torch.zeros(num_tasks, dtype=torch.float64, device=dev)
        self.mean = torch.zeros(num_tasks, dtype=torch.float64, device=dev)
        self.m2 = torch.zeros(num_tasks, dtype=torch.float64, device=dev)

    def std(self) -> torch.Tensor:
        """(num_tasks,) the current scale of each task (1 before any sample)."""
        var = torch.where(self.count > 1, self.m2 / self.count.clamp(min=1), torch.ones_like(self.m2))
        return torch.sqrt(var + self.eps)

    def scale(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """The rewards of one vector step, scaled; updates the statistics with this step first."""
        if not self.enabled:
            return reward
        self.ret = self.ret * self.gamma.to(torch.float64) + reward.to(torch.float64)
        for t, rows in self._rows:
            x = self.ret[rows]
            n = float(x.numel())
            bm, bv = x.mean(), x.var(unbiased=False)
            delta, tot = bm - self.mean[t], self.count[t] + n
            self.mean[t] += delta * n / tot
            self.m2[t] += bv * n + delta * delta * self.count[t] * n / tot
            self.count[t] = tot
        self.ret = torch.where(done, torch.zeros_like(self.ret), self.ret)
        return (reward / self.std()[self.task_ids].to(reward.dtype)).to(reward.dtype)

    def state_dict(self) -> dict:
        return {"ret": self.ret.clone(), "count": self.count.clone(), "mean": self.mean.clone(), "m2": self.m2.clone()}

    def load_state_dict(self, state: dict) -> None:
        for k in ("ret", "count", "mean", "m2"):
            getattr(self, k).copy_(state[k])
