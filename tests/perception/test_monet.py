"""MONet: masks are a partition of unity, the loss of eq. 1 is finite and falls on a tiny dataset, ARI, loading."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from bbhgg.perception import MONet, MONetConfig, generate_dataset, load_monet
from bbhgg.perception._io import save_atomic
from bbhgg.perception.metrics import adjusted_rand_index, foreground_ari
from bbhgg.perception.monet import images_to_float

TINY = MONetConfig(image_size=32, attention_channels=(8, 16), encoder_channels=(8, 8, 8), encoder_hidden=16,
                   decoder_channels=8)


@pytest.fixture(scope="module")
def tiny_images(tmp_path_factory):
    ds = generate_dataset(tmp_path_factory.mktemp("ds32"), 32, seed=5, size=32, progress=False)
    return torch.from_numpy(np.ascontiguousarray(ds.images)), np.asarray(ds.masks)


@pytest.mark.parametrize("norm", ["instance", "batch"])
def test_masks_partition_the_image(norm):
    torch.manual_seed(0)
    net = MONet(MONetConfig(**{**TINY.to_dict(), "attention_channels": (8, 16), "encoder_channels": (8, 8, 8),
                               "norm": norm})).eval()
    m = net.masks(torch.rand(3, 3, 32, 32))
    assert m.shape == (3, 6, 32, 32)
    assert torch.allclose(m.sum(1), torch.ones(3, 32, 32), atol=1e-5)
    assert (m >= 0).all()


@pytest.mark.parametrize("recon", ["mixture", "weighted"])
def test_loss_finite_and_decreasing_on_a_tiny_dataset(tiny_images, recon):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    images, _ = tiny_images
    net = MONet(MONetConfig(**{**TINY.to_dict(), "attention_channels": (8, 16), "encoder_channels": (8, 8, 8),
                               "recon": recon}))
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    x = images_to_float(images[:16])
    losses = []
    for _ in range(25):
        out = net.loss(x)
        assert all(torch.isfinite(out[k]).all() for k in ("loss", "nll", "kl_latent", "kl_mask"))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        losses.append(float(out["loss"].detach()))
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])


def test_weighted_nll_bounds_the_mixture_nll():
    """Jensen: -log sum_k m_k p_k <= -sum_k m_k log p_k, so the authors' weighted NLL is never below eq. 1's."""
    torch.manual_seed(0)
    net = MONet(TINY)
    x = torch.rand(2, 3, 32, 32)
    out = net.loss(x)
    assert out["loss"].isfinite()
    torch.manual_seed(1)
    a = net.loss(x)["nll"]
    net.cfg = MONetConfig(**{**TINY.to_dict(), "attention_channels": (8, 16), "encoder_channels": (8, 8, 8),
                             "recon": "weighted"})
    torch.manual_seed(1)
    b = net.loss(x)["nll"]
    assert float(b) >= float(a) - 1e-3


@pytest.mark.parametrize("bad", [torch.rand(2, 4, 32, 32), torch.rand(2, 3, 16, 16), torch.rand(3, 32, 32),
                                 torch.randint(0, 255, (2, 3, 32, 32), dtype=torch.uint8)])
def test_bad_images_raise(bad):
    with pytest.raises(ValueError, match="MONet expects"):
        MONet(TINY).masks(bad)


def test_bad_configs():
    with pytest.raises(ValueError, match="recon"):
        MONetConfig(recon="sum")
    with pytest.raises(ValueError, match="divisible"):
        MONetConfig(image_size=30)


def test_checkpoint_round_trip_and_errors(tmp_path):
    net = MONet(TINY)
    path = save_atomic({"config": TINY.to_dict(), "model": net.state_dict()}, tmp_path / "monet.pt")
    back = load_monet(path)
    x = torch.rand(2, 3, 32, 32)
    assert torch.allclose(back.masks(x), net.eval().masks(x))
    with pytest.raises(FileNotFoundError, match="train_monet"):
        load_monet(tmp_path / "missing.pt")
    (tmp_path / "corrupt.pt").write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="not a readable MONet checkpoint"):
        load_monet(tmp_path / "corrupt.pt")
    save_atomic({"config": TINY.to_dict(), "model": {"nope": torch.zeros(1)}}, tmp_path / "wrong.pt")
    with pytest.raises(ValueError, match="known layout"):
        load_monet(tmp_path / "wrong.pt")
    save_atomic([1, 2], tmp_path / "list.pt")
    with pytest.raises(ValueError, match="expected a dict"):
        load_monet(tmp_path / "list.pt")


def _rand_index_by_pairs(a, b):
    """Unadjusted agreement by brute force over pairs: a check of the contingency-table arithmetic."""
    same = [(a[i] == a[j], b[i] == b[j]) for i, j in itertools.combinations(range(len(a)), 2)]
    return sum(x == y for x, y in same) / len(same)


def test_ari_against_pair_counting():
    rng = np.random.default_rng(0)
    # identical partitions (any renaming) -> 1; independent random ones -> about 0
    a = rng.integers(0, 4, 200)
    assert adjusted_rand_index(a, (a + 7) * 3) == pytest.approx(1.0)
    assert abs(adjusted_rand_index(a, rng.integers(0, 4, 200))) < 0.05
    # the adjusted index is an affine map of the Rand index for fixed marginals: check on a small case by hand
    t, p = np.array([0, 0, 0, 1, 1, 1]), np.array([0, 0, 1, 1, 2, 2])
    ri = _rand_index_by_pairs(t, p)
    assert ri == pytest.approx(10 / 15)
    # by hand: index sum C(n_ij, 2) = 2, expected 6 * 3 / 15 = 1.2, max (6 + 3) / 2 = 4.5
    assert adjusted_rand_index(t, p) == pytest.approx((2 - 1.2) / (4.5 - 1.2))
    with pytest.raises(ValueError):
        adjusted_rand_index(t, p[:3])


def test_foreground_ari_ignores_background():
    gt = np.array([[0, 1, 1], [0, 2, 2]])
    perfect = np.zeros((3, 2, 3))
    perfect[0, :, 0] = 1                      # background slot: irrelevant
    perfect[1, 0, 1:] = 1
    perfect[2, 1, 1:] = 1
    assert foreground_ari(gt, perfect) == pytest.approx(1.0)
    merged = np.zeros((3, 2, 3))
    merged[1] = 1
    assert foreground_ari(gt, merged) == pytest.approx(0.0)
    assert np.isnan(foreground_ari(np.zeros((2, 2), int), merged[:, :2, :2]))
