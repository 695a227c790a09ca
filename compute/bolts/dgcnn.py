"""A small DGCNN point segmenter (Wang et al. 2019) for bolt / not-bolt per ROI point.

Input (B, 6, N): xyz centred on the ROI and divided by its radius, plus the three
eigenvalues of the local covariance normalised to sum 1. Output (B, N) logits; bolt
points are those with sigmoid > threshold. Layout: spatial transform net on xyz ->
three EdgeConv blocks, each on a kNN graph rebuilt in its own feature space (dynamic
graph) -> concatenation -> shared MLP with a global max-pooled context -> one logit.
Kept small (~60 k parameters) so that it trains and runs on two CPU cores.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn


def _sq_distances(x: torch.Tensor) -> torch.Tensor:
    """Squared distances (B, N, N) between the points of x (B, C, N)."""
    xt = x.transpose(1, 2)  # B N C
    sq = (xt * xt).sum(-1)  # B N
    return sq.unsqueeze(2) - 2.0 * xt @ x + sq.unsqueeze(1)


def knn_reference(x: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, N, k) of the k nearest neighbours of each point (itself included),
    nearest first; x: (B, C, N). Plain ``torch.topk``."""
    return _sq_distances(x).topk(k, dim=-1, largest=False).indices


def knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """``knn_reference`` with the selection in one numba pass over the distance rows
    (``kernel.knn_rows``: about 15 ms instead of 36 ms for 16 ROIs of 512 points on two
    cores). The graph takes no gradient, so the distances are detached."""
    from compute.bolts.kernel import knn_rows

    d = _sq_distances(x.detach())
    B, N, _ = d.shape
    if not 0 < k <= N:
        raise ValueError(f"knn: k={k} neighbours asked of {N} points")  # as torch.topk refuses
    out = np.empty((B * N, k), dtype=np.int64)
    knn_rows(d.reshape(B * N, N).numpy(), int(k), out)
    return torch.from_numpy(out).view(B, N, k)


def gather_neighbours(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, C, N), idx (B, N, k) -> neighbour values (B, C, N, k)."""
    B, C, N = x.shape
    k = idx.shape[2]
    flat = idx.reshape(B, 1, N * k).expand(-1, C, -1)
    return torch.gather(x, 2, flat).view(B, C, N, k)


def _conv1d(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv1d(cin, cout, 1, bias=False), nn.BatchNorm1d(cout), nn.LeakyReLU(0.2))


class EdgeConv(nn.Module):
    """One EdgeConv block: h_ij = act(BN(W [x_j - x_i, x_i])), max over the k neighbours j.

    The linear map is split as W1 x_j + (W2 - W1) x_i, so it runs on N points and only
    the projected neighbour values are gathered (same function, a fraction of the cost).
    The kNN graph is rebuilt from the block's own input (dynamic graph) unless given.
    """

    def __init__(self, cin: int, cout: int, k: int):
        super().__init__()
        self.k = k
        self.nb = nn.Conv1d(cin, cout, 1, bias=False)
        self.ctr = nn.Conv1d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.act = nn.LeakyReLU(0.2)

    def forward(self, x: torch.Tensor, idx: torch.Tensor | None = None) -> torch.Tensor:
        """(B, C, N) -> (B, cout, N)."""
        if idx is None:
            idx = knn(x, self.k)
        a = self.nb(x)
        e = gather_neighbours(a, idx) + (self.ctr(x) - a).unsqueeze(-1)
        return self.act(self.bn(e)).max(dim=-1).values


class TNet(nn.Module):
    """Spatial transform: predicts a 3 x 3 matrix (initialised to identity) applied to xyz."""

    def __init__(self, k: int, width: int = 32):
        super().__init__()
        self.edge = EdgeConv(3, width, k)
        self.point = _conv1d(width, 2 * width)
        self.fc = nn.Sequential(nn.Linear(2 * width, width), nn.LeakyReLU(0.2), nn.Linear(width, 9))
        nn.init.zeros_(self.fc[-1].weight)
        with torch.no_grad():
            self.fc[-1].bias.copy_(torch.eye(3).flatten())

    def forward(self, xyz: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
        """xyz (B, 3, N), its kNN graph idx (B, N, k) -> (B, 3, 3)."""
        h = self.point(self.edge(xyz, idx)).max(dim=-1).values
        return self.fc(h).view(-1, 3, 3)


class BoltDGCNN(nn.Module):
    """Per-point bolt segmenter. forward(x: (B, 6, N)) -> logits (B, N)."""

    def __init__(self, k: int = 12, width: int = 32, emb: int = 128):
        super().__init__()
        self.hparams = {"k": k, "width": width, "emb": emb}
        self.tnet = TNet(k, width)
        self.ec1 = EdgeConv(6, width, k)
        self.ec2 = EdgeConv(width, width, k)
        self.ec3 = EdgeConv(width, width, k)
        self.embed = _conv1d(3 * width, emb)
        self.head = nn.Sequential(
            _conv1d(3 * width + emb, 64), nn.Dropout(0.3), _conv1d(64, 32), nn.Conv1d(32, 1, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        xyz, feat = x[:, :3], x[:, 3:]
        idx = knn(xyz, self.hparams["k"])  # first graph in xyz space, shared with the T-net
        xyz = torch.bmm(self.tnet(xyz, idx), xyz)
        h1 = self.ec1(torch.cat([xyz, feat], dim=1), idx)
        h2 = self.ec2(h1)
        h3 = self.ec3(h2)
        local = torch.cat([h1, h2, h3], dim=1)
        g = self.embed(local).max(dim=-1, keepdim=True).values.expand(-1, -1, x.shape[2])
        return self.head(torch.cat([local, g], dim=1)).squeeze(1)


def weighted_bce(logits: torch.Tensor, target: torch.Tensor, pos_weight: float,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean BCE with positives weighted by ``pos_weight``; ``mask`` (same shape) drops points."""
    w = torch.where(target > 0.5, torch.full_like(target, pos_weight), torch.ones_like(target))
    if mask is not None:
        w = w * mask
    loss = nn.functional.binary_cross_entropy_with_logits(logits, target, weight=w, reduction="sum")
    return loss / w.sum().clamp_min(1.0)


def save_model(model: BoltDGCNN, path, meta: dict) -> None:
    """Weights + hyper-parameters + metadata (normalisation, training facts) in one .pt file.
    ``meta`` is reduced to plain JSON types so ``load_model`` can use ``weights_only=True``."""
    import io
    import json

    from compute.atomic import atomic_write_bytes

    buf = io.BytesIO()
    state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    meta = json.loads(json.dumps(meta, default=str))
    torch.save({"hparams": model.hparams, "state_dict": state, "meta": meta}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_model(path) -> tuple[BoltDGCNN, dict]:
    """(model in eval mode, meta) from a file written by ``save_model``."""
    ck = torch.load(path, map_location="cpu", weights_only=True)
    model = BoltDGCNN(**ck["hparams"])
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, ck.get("meta", {})
