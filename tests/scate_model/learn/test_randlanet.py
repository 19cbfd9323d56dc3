"""RandLA-Net helpers."""

from __future__ import annotations

import torch

from scate_model.learn.randlanet import RandLANet, SharedMLP, gather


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


def test_shared_mlp_sees_the_size_of_its_input_only_with_a_bias() -> None:
    """Linear without bias + per-point LayerNorm maps x and 5 x alike (the reason for
    ``ModelConfig.geometry_bias``); with a bias the two differ."""
    torch.manual_seed(0)
    x = torch.randn(64, 4)
    blind, seeing = SharedMLP(4, 8), SharedMLP(4, 8, bias=True)
    with torch.no_grad():
        seeing.linear.bias.copy_(torch.linspace(-1.0, 1.0, 8))
        torch.testing.assert_close(blind(5.0 * x), blind(x), atol=2e-3, rtol=0.0)  # LN epsilon
        assert (seeing(5.0 * x) - seeing(x)).abs().max() > 0.1


def test_geometry_bias_puts_biases_in_the_layers_that_read_metres_only() -> None:
    plain = RandLANet(4, (8, 16), 16)
    biased = RandLANet(4, (8, 16), 16, geometry_bias=True)
    extra = set(biased.state_dict()) - set(plain.state_dict())
    assert extra == {
        "fc0.linear.bias",
        "encoder.0.lfa.pos1.linear.bias",
        "encoder.1.lfa.pos1.linear.bias",
    }


def test_chunked_inference_equals_the_one_pass_forward(monkeypatch) -> None:
    """Without autograd the LFA works through the points in chunks and the sub-sampling pool
    uses ``amax``; the features equal those of the one-pass autograd forward (training's), to
    float rounding, for chunk sizes that do not divide the point counts."""
    import numpy as np

    import scate_model.learn.randlanet as randlanet
    from scate_model.learn.neighbours import build_levels, collate

    rng = np.random.default_rng(0)
    clouds = [
        build_levels(
            rng.uniform(-5.0, 5.0, (700, 3)).astype(np.float32),
            num_levels=2,
            sub_ratio=4,
            k=8,
            rng=np.random.default_rng(i),
        )
        for i in range(2)
    ]
    levels = collate(clouds)  # two clouds: a chunk must not mix them up
    torch.manual_seed(0)
    net = RandLANet(3, (8, 16), 16, geometry_bias=True).eval()
    reference = net(levels).detach()  # autograd on: one pass, max(dim).values
    chunks = []
    geometry = randlanet.LocalFeatureAggregation._geometry

    def counting(self, xyz, neighbours, start):
        chunks.append(neighbours.shape[1])
        return geometry(self, xyz, neighbours, start)

    monkeypatch.setattr(randlanet.LocalFeatureAggregation, "_geometry", counting)
    # level 0: 700 points, widest neighbourhood tensor 8 x (2 * 4); level 1: 175 points, 8 x 16
    level0, level1 = [148] * 4 + [108], [74, 74, 27]
    for elements, expected in (
        (8 * 8 * 148, level0 * 2 + level1 * 2),  # both rounds of each level
        (8 * 8 * 100, [100] * 14 + [50, 50, 50, 25] * 2),
        (1 << 30, [700, 175]),  # one pass per level
    ):
        monkeypatch.setattr(randlanet, "CHUNK_ELEMENTS", elements)
        chunks.clear()
        with torch.no_grad():
            out = net(levels)
        torch.testing.assert_close(out, reference, rtol=1e-6, atol=1e-6)
        assert chunks == expected
