"""A 2-process gloo DDP run leaves identical parameters on both ranks."""

import os
import socket

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from crl.data import RandomCrop, make_dataset
from crl.train.batches import training_batches
from crl.train.distributed import DistContext
from crl.train.run_log import NullRunLog
from crl.train.solver_config import SolverConfig
from crl.train.trainer import LoopSettings, Trainer
from tests.test_train_loop import standin_model


def free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def run_rank(rank, world_size, port, out_dir):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=world_size)
    try:
        context = DistContext(rank=rank, world_size=world_size)
        dataset = make_dataset("synthetic", None, "train", length=8, height=48, width=96,
                               max_disparity=16)
        model = standin_model(1)
        if rank == 1:  # different initial weights: DDP must broadcast rank 0's
            with torch.no_grad():
                for p in model.parameters():
                    p.add_(1.0)
        solver = SolverConfig(base_lr=1e-2, max_iter=3, type="ADAM", momentum=0.9, delta=1e-4,
                              weight_decay=4e-4, snapshot_after_train=False)

        def batches(start):
            return training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=1,
                                    start_iteration=start, num_replicas=world_size, rank=rank)

        first_batch = next(batches(0))["names"]
        trainer = Trainer(model, solver, batches, run_log=NullRunLog(), run_info={"segment": "1S"},
                          context=context, settings=LoopSettings(out_dir=out_dir))
        trainer.train()
        torch.save({"params": [p.detach() for p in model.parameters()], "names": first_batch},
                   os.path.join(out_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def test_two_rank_gloo_run_keeps_parameters_identical(tmp_path):
    mp.spawn(run_rank, args=(2, free_port(), str(tmp_path)), nprocs=2, join=True)
    rank0, rank1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert rank0["names"] != rank1["names"]  # each rank saw its own share of the data
    for a, b in zip(rank0["params"], rank1["params"]):
        assert torch.equal(a, b)
    torch.manual_seed(0)
    untrained = standin_model(1)
    assert not all(torch.equal(a, p) for a, p in zip(rank0["params"], untrained.parameters()))
