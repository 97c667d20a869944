import numpy as np
import pytest

from cml.data.codec import HeatmapCodec


@pytest.mark.parametrize(
    ("input_size", "heatmap_size", "sigma"),
    [((224, 224), (224, 224), 3.0), ((128, 128), (64, 64), 1.5), ((96, 128), (48, 32), 1.0)],
)
def test_round_trip_within_half_a_heatmap_pixel_everywhere(input_size, heatmap_size, sigma) -> None:
    codec = HeatmapCodec(input_size, heatmap_size, sigma)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(100):
        # anywhere in the image, borders included
        p = (rng.uniform(0, 1, (8, 2)) * np.array(input_size) - 0.5).astype(np.float32)
        dec = codec.decode(codec.encode(p, np.ones(8)))
        worst = max(worst, float(np.abs(codec.to_heatmap(dec.positions) - codec.to_heatmap(p)).max()))
    assert worst < 0.5
    # sub-pixel, not bare argmax: far better than the 0.5 px rounding of an argmax
    assert worst < 0.05


def test_decoding_is_subpixel_not_argmax() -> None:
    codec = HeatmapCodec((64, 64), (64, 64), 2.0)
    p = np.array([[10.3, 20.7]] * 8, np.float32)
    dec = codec.decode(codec.encode(p, np.ones(8)))
    np.testing.assert_allclose(dec.positions, p, atol=1e-3)


def test_invisible_landmarks_get_empty_maps_and_batches_decode() -> None:
    codec = HeatmapCodec((32, 32), (16, 16), 1.0)
    p = np.full((8, 2), 10.5, np.float32)  # lands on a heatmap pixel centre
    vis = np.array([1, 0, 1, 0, 1, 0, 1, 0])
    hm = codec.encode(p, vis)
    assert hm.shape == (8, 16, 16)
    assert hm[1].max() == 0 and hm[0].max() == pytest.approx(1.0, abs=0.05)
    batch = np.stack([hm, hm])
    dec = codec.decode(batch)
    assert dec.positions.shape == (2, 8, 2) and dec.covariance.shape == (2, 8, 2, 2)


def test_covariance_measures_spread_and_uncertainty_is_its_largest_eigenvalue() -> None:
    codec = HeatmapCodec((64, 64), (64, 64), 2.0, cov_radius=12)
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float64)
    # an anisotropic Gaussian: sigma_x = 4, sigma_y = 2
    hm = np.exp(-((xx - 30) ** 2) / (2 * 16) - ((yy - 32) ** 2) / (2 * 4))[None].astype(np.float32)
    dec = codec.decode(hm)
    cov = dec.covariance[0]
    assert cov[0, 0] == pytest.approx(16, rel=0.05)
    assert cov[1, 1] == pytest.approx(4, rel=0.05)
    assert abs(cov[0, 1]) < 0.1
    assert dec.uncertainty[0] == pytest.approx(cov[0, 0], rel=1e-4)
    sharper = codec.decode(codec.encode(np.array([[30.0, 32.0]]), np.ones(1)))
    assert sharper.uncertainty[0] < dec.uncertainty[0]
