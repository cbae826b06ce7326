#!/usr/bin/env python3
"""The paper's method written as a control engineer would in PyTorch, for a speed comparison
with jointlab (bench/pytorch/compare.sh runs both on one core, side by side).

The same experiment as `examples/ci/paper-method.json`: the paper's joint (Table 1) driven by the
paper's sine (0.52 deg, 1 Hz, 3.5 s) through its P-PI cascade, simulated by RK4 at 10 us with the
input held over each 1 ms period (plain Python floats: a notebook's plant loop); the first second
of u = r identified by the paper's RKNN (4 states; f: 16 tanh, h: 8, i: 8 on 5 + 5 past samples;
RK4 at 2 ms; cost (5): one rollout, mean squared error + 1e-6 ||theta||^2; L-BFGS, 500
iterations, float64, autograd); the feed-forward network (41 future reference samples, 16 tanh,
u = r + c) trained through the model by cost (7) (2 s from rest, 0.5 s washout, 1e-6 ||theta||^2,
0.1 mean squared step of u; L-BFGS, 100 iterations); then applied from 1.5 s on the plant.
Prints one JSON object: the wall time of each phase and the settled tracking (2.5 .. 3.5 s).

Standard library and torch only (Debian: python3-torch). One thread unless --threads says.
"""
import argparse
import json
import math
import time

import torch

# --- The plant (paper eqs. 8-13, Table 1; the continuous reading of eq. 11) ------------------
J_M, J_A, U_G = 0.0145, 1092.0, 203.52
PHI_B, PHI_LM, TAU_E0 = 0.15e-3, 0.29e-3, 210.0
C_LM, C_G, TAU_C0, R_G = 1.44e6, 8.94e6, 500.0, 764.0
P_1, I_1, P_2 = 2.0, 16.0, 8192.0


def stiffness(d):
    a = abs(d)
    if a <= PHI_B:
        return 0.0
    s = 1.0 if d > 0 else -1.0
    if a <= PHI_LM:
        return s * C_LM * (a - PHI_B)
    return s * (TAU_E0 + C_G * (a - PHI_LM))


def derivative(x, r):
    phi_m, w_m, phi_a, w_a, z = x
    e = P_2 * (r - phi_a) - w_m
    tau_e = stiffness(phi_m / U_G - phi_a)
    fr = 0.0 if w_a == 0.0 else R_G * w_a + TAU_C0 * (1.0 if w_a > 0 else -1.0)
    return (w_m, (P_1 * e + I_1 * z - tau_e / U_G) / J_M, w_a, (tau_e - fr) / J_A, e)


def simulate(u, steps=100, h=1e-5):
    """phi_A at each 1 ms sample for the inputs u (rad), from rest."""
    x = (0.0, 0.0, 0.0, 0.0, 0.0)
    out = []
    for r in u:
        out.append(x[2])
        for _ in range(steps):
            k1 = derivative(x, r)
            k2 = derivative(tuple(a + 0.5 * h * b for a, b in zip(x, k1)), r)
            k3 = derivative(tuple(a + 0.5 * h * b for a, b in zip(x, k2)), r)
            k4 = derivative(tuple(a + h * b for a, b in zip(x, k3)), r)
            x = tuple(a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e)
                      for a, b, c, d, e in zip(x, k1, k2, k3, k4))
    return out


# --- Networks -----------------------------------------------------------------------------
class Mlp(torch.nn.Module):
    def __init__(self, n_in, n_hidden, n_out, gain_out=0.5):
        super().__init__()
        self.hidden = torch.nn.Linear(n_in, n_hidden, dtype=torch.float64)
        self.out = torch.nn.Linear(n_hidden, n_out, dtype=torch.float64)
        with torch.no_grad():
            self.hidden.weight.normal_(0.0, 1.0 / math.sqrt(n_in))
            self.hidden.bias.zero_()
            self.out.weight.normal_(0.0, gain_out / math.sqrt(n_hidden))
            self.out.bias.zero_()

    def forward(self, x):
        return self.out(torch.tanh(self.hidden(x)))


@torch.jit.script
def rknn_rollout(fx: torch.Tensor, fu: torch.Tensor, fb: torch.Tensor, fo: torch.Tensor,
                 fob: torch.Tensor, hw: torch.Tensor, hb: torch.Tensor, ho: torch.Tensor,
                 hob: torch.Tensor, x: torch.Tensor, u: torch.Tensor, hs: float) -> torch.Tensor:
    """RK4 rollout of x' = f(x, u), y = h(x): x (batch, states), u (n, batch) scaled; the
    input is held over each step, so its share of f's first layer is computed once a step."""
    ys = []
    for k in range(u.shape[0]):
        ys.append((torch.tanh(x @ hw.t() + hb) @ ho.t() + hob)[:, 0])
        c = u[k].unsqueeze(1) * fu + fb
        k1 = torch.tanh(x @ fx.t() + c) @ fo.t() + fob
        k2 = torch.tanh((x + 0.5 * hs * k1) @ fx.t() + c) @ fo.t() + fob
        k3 = torch.tanh((x + 0.5 * hs * k2) @ fx.t() + c) @ fo.t() + fob
        k4 = torch.tanh((x + hs * k3) @ fx.t() + c) @ fo.t() + fob
        x = x + hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return torch.stack(ys)


class Rknn(torch.nn.Module):
    """x' = f(x, u) integrated by RK4 (scaled step hs), y = h(x), x0 = i(z)."""

    def __init__(self, states=4, n1=5, n2=5, hs=0.1):
        super().__init__()
        self.f = Mlp(states + 1, 16, states)
        self.h = Mlp(states, 8, 1)
        self.i = Mlp(n1 + n2, 8, states)
        self.hs = hs
        self.states = states

    def rollout(self, x, u):
        """x: (batch, states); u: (n, batch) scaled. Returns yhat (n, batch)."""
        w = self.f.hidden.weight
        return rknn_rollout(w[:, :self.states], w[:, self.states], self.f.hidden.bias,
                            self.f.out.weight, self.f.out.bias, self.h.hidden.weight,
                            self.h.hidden.bias, self.h.out.weight, self.h.out.bias, x, u,
                            self.hs)


def lbfgs(params, closure, iterations):
    opt = torch.optim.LBFGS(params, lr=1.0, max_iter=iterations, max_eval=int(iterations * 1.25),
                            tolerance_grad=1e-12, tolerance_change=1e-15, history_size=10,
                            line_search_fn="strong_wolfe")
    opt.step(closure)
    return opt.state[opt._params[0]]["n_iter"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--identify-iterations", type=int, default=500)
    ap.add_argument("--controller-iterations", type=int, default=100)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    t_all = time.perf_counter()
    dt, step, preview = 1e-3, 2e-3, 40
    n = 3500
    amp = math.radians(0.52)
    r = [amp * math.sin(2.0 * math.pi * 1.0 * k * dt) for k in range(n)]
    # Phase 1: the joint on u = r.
    t0 = time.perf_counter()
    y = simulate(r)
    plant_s = time.perf_counter() - t0
    # Phase 2a: the RKNN on the first second, at the model step.
    t0 = time.perf_counter()
    uw = r[0:1000:2]
    yw = y[0:1000:2]
    scale = max(abs(v) for v in yw)
    model = Rknn()
    lead = 5
    U = torch.tensor(uw, dtype=torch.float64) / scale
    Y = torch.tensor(yw, dtype=torch.float64) / scale
    z = torch.cat([U[lead - 5:lead], Y[lead - 5:lead]]).unsqueeze(0)
    params = list(model.parameters())

    def id_closure():
        model.zero_grad()
        x0 = model.i(z)
        yhat = model.rollout(x0, U[lead:].view(-1, 1))[:, 0]
        loss = torch.mean((yhat - Y[lead:]) ** 2) + 1e-6 * sum((p ** 2).sum() for p in params)
        loss.backward()
        return loss

    id_iters = lbfgs(params, id_closure, a.identify_iterations)
    identify_s = time.perf_counter() - t0
    for p in params:
        p.requires_grad_(False)
    # Phase 2b: the controller through the model, cost (7), 2 s from rest.
    t0 = time.perf_counter()
    L, washout = 1000, 250
    rt = torch.tensor(r[0:2 * (L + preview):2], dtype=torch.float64) / scale  # at 2 ms
    windows = torch.stack([rt[k:k + preview + 1] for k in range(L)])  # (L, 41)
    ctrl = Mlp(preview + 1, 16, 1, gain_out=0.0)
    cparams = list(ctrl.parameters())
    x_rest = model.i(torch.zeros(1, 10, dtype=torch.float64))

    def ctrl_closure():
        ctrl.zero_grad()
        u = rt[:L] + ctrl(windows)[:, 0]
        yhat = model.rollout(x_rest, u.view(-1, 1))[:, 0]
        e = yhat[washout:] - rt[washout:L]
        loss = (torch.mean(e ** 2) + 0.1 * torch.mean((u[1:] - u[:-1]) ** 2)
                + 1e-6 * sum((p ** 2).sum() for p in cparams))
        loss.backward()
        return loss

    ctrl_iters = lbfgs(cparams, ctrl_closure, a.controller_iterations)
    train_s = time.perf_counter() - t0
    # Phase 3: applied from 1.5 s, the preview at 2 ms spacing (linear interpolation, held at
    # the end), the correction bounded by the reference's peak.
    t0 = time.perf_counter()

    def at(s):
        if s >= n - 1:
            return r[-1]
        i = int(s)
        return r[i] + (s - i) * (r[i + 1] - r[i])

    u = list(r)
    with torch.no_grad():
        ks = range(1500, n)
        win = torch.tensor([[at(k + 2.0 * j) / scale for j in range(preview + 1)] for k in ks],
                           dtype=torch.float64)
        corr = ctrl(win)[:, 0] * scale
    for i, k in enumerate(ks):
        u[k] = r[k] + max(-amp, min(amp, float(corr[i])))
    yc = simulate(u)
    plant_s += time.perf_counter() - t0
    err = [abs(yc[k] - r[k]) for k in range(2500, n)]
    base = [abs(y[k] - r[k]) for k in range(2500, n)]
    print(json.dumps({
        "whole_s": time.perf_counter() - t_all,
        "plant_s": plant_s,
        "identify_s": identify_s,
        "identify_iterations": int(id_iters),
        "train_s": train_s,
        "controller_iterations": int(ctrl_iters),
        "settled_max_error_deg": math.degrees(max(err)),
        "settled_rmse_deg": math.degrees(math.sqrt(sum(e * e for e in err) / len(err))),
        "baseline_settled_max_error_deg": math.degrees(max(base)),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
