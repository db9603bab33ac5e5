"""PyTorch peer for benches/train_updates.rs: a plain TD3+BC update (the authors' reference
algorithm) at batch 256, obs 40, act 10, on 2 threads. Prints one JSON line with updates/s.

Usage: python td3bc_torch.py [--updates N] [--threads T]
"""
import argparse
import copy
import json
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class Actor(nn.Module):
    def __init__(self, s, a):
        super().__init__()
        self.l1, self.l2, self.l3 = nn.Linear(s, 256), nn.Linear(256, 256), nn.Linear(256, a)

    def forward(self, x):
        return torch.tanh(self.l3(F.relu(self.l2(F.relu(self.l1(x))))))


class Critic(nn.Module):
    def __init__(self, s, a):
        super().__init__()
        self.l1, self.l2, self.l3 = nn.Linear(s + a, 256), nn.Linear(256, 256), nn.Linear(256, 1)
        self.l4, self.l5, self.l6 = nn.Linear(s + a, 256), nn.Linear(256, 256), nn.Linear(256, 1)

    def forward(self, s, a):
        sa = torch.cat([s, a], 1)
        q1 = self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))
        q2 = self.l6(F.relu(self.l5(F.relu(self.l4(sa)))))
        return q1, q2

    def q1(self, s, a):
        sa = torch.cat([s, a], 1)
        return self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--updates", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    n, s_dim, a_dim, batch = 100_000, 40, 10, 256
    S, A, S2 = torch.randn(n, s_dim), torch.rand(n, a_dim) * 2 - 1, torch.randn(n, s_dim)
    R, ND = torch.randn(n, 1), (torch.rand(n, 1) > 0.01).float()
    actor, critic = Actor(s_dim, a_dim), Critic(s_dim, a_dim)
    actor_t, critic_t = copy.deepcopy(actor), copy.deepcopy(critic)
    a_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    c_opt = torch.optim.Adam(critic.parameters(), lr=3e-4)
    gamma, tau, noise, clip, freq, alpha = 0.99, 0.005, 0.2, 0.5, 2, 2.5

    def step(it):
        idx = torch.randint(0, n, (batch,))
        s, a, s2, r, nd = S[idx], A[idx], S2[idx], R[idx], ND[idx]
        with torch.no_grad():
            eps = (torch.randn_like(a) * noise).clamp(-clip, clip)
            a2 = (actor_t(s2) + eps).clamp(-1, 1)
            tq1, tq2 = critic_t(s2, a2)
            y = r + nd * gamma * torch.min(tq1, tq2)
        q1, q2 = critic(s, a)
        c_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        c_opt.zero_grad()
        c_loss.backward()
        c_opt.step()
        if it % freq == 0:
            pi = actor(s)
            q = critic.q1(s, pi)
            lmbda = alpha / q.abs().mean().detach()
            a_loss = -lmbda * q.mean() + F.mse_loss(pi, a)
            a_opt.zero_grad()
            a_loss.backward()
            a_opt.step()
            with torch.no_grad():
                for p, tp in zip(critic.parameters(), critic_t.parameters()):
                    tp.mul_(1 - tau).add_(p, alpha=tau)
                for p, tp in zip(actor.parameters(), actor_t.parameters()):
                    tp.mul_(1 - tau).add_(p, alpha=tau)

    for it in range(1, 51):  # warm-up
        step(it)
    t0 = time.perf_counter()
    for it in range(1, args.updates + 1):
        step(it)
    dt = time.perf_counter() - t0
    print(json.dumps({"updates_per_s": args.updates / dt, "threads": args.threads, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
