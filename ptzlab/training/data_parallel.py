"""This process's place in a data-parallel training run (``torch.distributed``; one process otherwise).

:class:`DistributedRun` initialises the process group when launched by torchrun (gloo on CPU, nccl on
GPUs) and lets every process agree on a mean (:meth:`DistributedRun.mean`) or on whether any of them
says yes (:meth:`DistributedRun.any`); rank 0 is the ``main`` process (checkpoints, progress).
"""

from __future__ import annotations

import os

import torch


class DistributedRun:
    """torch.distributed facts for this process (a single process when not launched by torchrun).
    Lesson 3."""

    def __init__(self, enabled: bool, device):
        self.enabled = enabled
        self.rank, self.world = 0, 1
        if enabled:
            import torch.distributed as dist

            if not dist.is_initialized():
                if "RANK" not in os.environ:
                    raise ValueError(
                        "--ddp needs torchrun: python -m torch.distributed.run --nproc_per_node N "
                        "-m ptzlab train --ddp ..."
                    )
                backend = "nccl" if torch.device(device).type == "cuda" else "gloo"
                dist.init_process_group(backend)
            self.rank, self.world = dist.get_rank(), dist.get_world_size()

    @property
    def main(self) -> bool:
        return self.rank == 0

    def mean(self, value: float, device) -> float:
        if not self.enabled:
            return value
        import torch.distributed as dist

        t = torch.tensor([float(value)], dtype=torch.float64, device=device)
        dist.all_reduce(t)
        return float(t.item()) / self.world

    def any(self, flag: bool, device) -> bool:
        if not self.enabled:
            return flag
        import torch.distributed as dist

        t = torch.tensor([1.0 if flag else 0.0], device=device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0)
