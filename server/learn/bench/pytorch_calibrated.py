"""The paper's calibrated-feature training in PyTorch, on the data `attune` exports.

Run by `attune bench calibrated --against-pytorch`, which writes the input (`--data`, JSON): the
state rows, the labelled pairs, Table 1's settings, attune's initial weights and the minibatch
order of every epoch, so both implementations start from the same network and see the same
batches. Trains `--repeat` times on one thread, timing the training loop only (no import, no
loading), and prints one JSON line: the times, the loss of the first and last epoch and the
trained parameters in attune's layout (weights input-major, then biases, layer by layer), from
which attune computes the test MSE with its own evaluation.

The model is Appendix A's: Linear(24, 32), LeakyReLU, twice more 32 wide, Linear(32, 1); the loss
the Bradley-Terry cross-entropy of sigmoid(z1 - z2), equal answers weighted by lambda_FE, plus
lambda_reg (z1^2 + z2^2), averaged over the minibatch; Adam with torch's (coupled, L2) weight decay.
"""

import argparse
import json
import time

import numpy as np
import torch
import torch.nn.functional as F


def build(layers, params):
    """A torch MLP from attune's layer shapes and flat parameters."""
    mods = []
    offset = 0
    for i, (n_in, n_out) in enumerate(layers):
        lin = torch.nn.Linear(n_in, n_out)
        w = np.asarray(params[offset:offset + n_in * n_out], dtype=np.float32).reshape(n_in, n_out)
        offset += n_in * n_out
        b = np.asarray(params[offset:offset + n_out], dtype=np.float32)
        offset += n_out
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(w.T.copy()))
            lin.bias.copy_(torch.from_numpy(b))
        mods.append(lin)
        if i + 1 < len(layers):
            mods.append(torch.nn.LeakyReLU(0.01))
    return torch.nn.Sequential(*mods)


def flatten(model):
    """The trained parameters in attune's layout."""
    out = []
    for m in model:
        if isinstance(m, torch.nn.Linear):
            out.extend(m.weight.detach().numpy().T.reshape(-1).tolist())
            out.extend(m.bias.detach().numpy().tolist())
    return out


def train(data, rows, first, second, labels):
    cfg = data["config"]
    model = build(data["layers"], data["init"])
    opt = torch.optim.Adam(model.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"])
    batch = cfg["batch"]
    equal_weight, logit_reg = cfg["equal_weight"], cfg["logit_reg"]
    curve = []
    for order in data["orders"]:
        order = torch.tensor(order, dtype=torch.long)
        total, batches = 0.0, 0
        for start in range(0, len(order), batch):
            idx = order[start:start + batch]
            x1, x2, y = rows[first[idx]], rows[second[idx]], labels[idx]
            z = model(torch.cat([x1, x2])).squeeze(1)
            z1, z2 = z[: len(idx)], z[len(idx):]
            d = z1 - z2
            w = torch.where(y == 0.5, torch.full_like(y, equal_weight), torch.ones_like(y))
            ce = y * F.softplus(-d) + (1 - y) * F.softplus(d)
            loss = (w * ce + logit_reg * (z1 * z1 + z2 * z2)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item()
            batches += 1
        curve.append(total / batches)
    return model, curve


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with open(args.data) as f:
        data = json.load(f)
    rows = torch.tensor(np.asarray(data["rows"], dtype=np.float32).reshape(-1, data["width"]))
    pairs = np.asarray(data["pairs"], dtype=np.float64)
    first = torch.tensor(pairs[:, 0].astype(np.int64))
    second = torch.tensor(pairs[:, 1].astype(np.int64))
    labels = torch.tensor(pairs[:, 2].astype(np.float32))
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        model, curve = train(data, rows, first, second, labels)
        times.append(time.perf_counter() - t)
    print(json.dumps({
        "torch": torch.__version__,
        "numpy": np.__version__,
        "threads": torch.get_num_threads(),
        "times_s": times,
        "first_epoch_loss": curve[0],
        "last_epoch_loss": curve[-1],
        "params": flatten(model),
    }))


if __name__ == "__main__":
    main()
