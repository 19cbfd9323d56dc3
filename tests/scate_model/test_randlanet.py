"""RandLA-Net helpers."""

from __future__ import annotations

import torch

from scate_model.randlanet import gather


def test_gather_picks_each_batch_rows_like_torch_gather() -> None:
    """The flattened ``index_select`` gives ``torch.gather``'s rows, batch by batch (an index
    into crop 1 must not read crop 0), and gradients reach the picked rows."""
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(3, 50, 7, generator=gen, requires_grad=True)
    idx = torch.randint(0, 50, (3, 20, 4), generator=gen)
    ref = torch.gather(x, 1, idx.reshape(3, -1).unsqueeze(-1).expand(-1, -1, 7))
    out = gather(x, idx)
    assert out.shape == (3, 20, 4, 7)
    assert torch.equal(out, ref.reshape(3, 20, 4, 7))
    out.sum().backward()
    counts = torch.zeros(3, 50)
    counts.scatter_add_(1, idx.reshape(3, -1), torch.ones(3, 80))
    torch.testing.assert_close(x.grad, counts.unsqueeze(-1).expand(-1, -1, 7))
