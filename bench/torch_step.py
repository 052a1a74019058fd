"""The training step of `gage bench --only step` in PyTorch on the CPU: an MLP 60-256-256-16
with ELU, batch 4096, MSE loss, Adam (lr 1e-3) after clip_grad_norm_ to 1.0, on 1 and on
2 threads. Prints one JSON object per thread count, as `gage bench --json` does:
{"name": "step.torch.1_thread", "value": <ms per step>, "unit": "ms", "torch": <version>}.

Usage: target/torch-venv/bin/python bench/torch_step.py [--seconds S]
(bench/torch-venv.sh makes target/torch-venv.)
"""

import argparse
import json
import time

import torch


def median_ms(step, seconds, rounds=5):
    """The median time of step() in ms over `rounds` rounds of about seconds / rounds."""
    step()
    times = []
    for _ in range(rounds):
        start, n = time.perf_counter(), 0
        while time.perf_counter() - start < seconds / rounds:
            step()
            n += 1
        times.append(1000.0 * (time.perf_counter() - start) / n)
    return sorted(times)[rounds // 2]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    torch.manual_seed(2)
    x = torch.rand(4096, 60) * 2 - 1
    y = torch.rand(4096, 16) * 2 - 1
    for threads, name in [(1, "1_thread"), (2, "2_threads")]:
        torch.set_num_threads(threads)
        net = torch.nn.Sequential(
            torch.nn.Linear(60, 256),
            torch.nn.ELU(),
            torch.nn.Linear(256, 256),
            torch.nn.ELU(),
            torch.nn.Linear(256, 16),
        )
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)

        def step():
            opt.zero_grad()
            loss = ((net(x) - y) ** 2).mean()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()

        ms = median_ms(step, args.seconds)
        line = {"name": f"step.torch.{name}", "value": ms, "unit": "ms", "torch": torch.__version__}
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
