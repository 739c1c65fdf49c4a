"""Geometry: intrinsics per scale, disp_to_depth, pose, back-projection/projection and warping."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from depthbins.geometry import (
    DEFAULT_NORMALISED_K,
    backproject,
    disp_to_depth,
    depth_to_disp,
    pixel_rays,
    project,
    scale_intrinsics,
    synthesize,
    transformation_from_parameters,
    warp,
)
from tests import monodepth2_ref as ref

H, W = 64, 192


def _K(batch=2, width=W, height=H):
    Ks, inv_Ks = scale_intrinsics(DEFAULT_NORMALISED_K, width, height, 4)
    return [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in Ks], [torch.from_numpy(k)[None].repeat(batch, 1, 1) for k in inv_Ks]


def test_intrinsics_rows_scale_with_integer_division():
    Ks, inv_Ks = scale_intrinsics(DEFAULT_NORMALISED_K, 416, 128, 4)
    assert Ks[3][0, 0] == pytest.approx(0.58 * (416 // 8))
    assert Ks[3][1, 1] == pytest.approx(1.92 * (128 // 8))
    assert Ks[3][0, 2] == pytest.approx(0.5 * 52) and Ks[3][1, 2] == pytest.approx(0.5 * 16)
    # a size that is not divisible shows the integer division
    Ks, _ = scale_intrinsics(DEFAULT_NORMALISED_K, 100, 30, 4)
    assert Ks[2][0, 0] == pytest.approx(0.58 * 25) and Ks[2][1, 1] == pytest.approx(1.92 * 7)
    for K, inv in zip(*scale_intrinsics(DEFAULT_NORMALISED_K, 416, 128, 4)):
        np.testing.assert_allclose(K @ inv, np.eye(4), atol=1e-5)
        assert K.dtype == np.float32 and inv.dtype == np.float32


def test_disp_to_depth_endpoints_and_inverse():
    scaled, depth = disp_to_depth(torch.tensor([0.0, 1.0]), 0.1, 100.0)
    assert depth[0].item() == pytest.approx(100.0) and depth[1].item() == pytest.approx(0.1)
    assert scaled[0].item() == pytest.approx(0.01) and scaled[1].item() == pytest.approx(10.0)
    d = torch.rand(100, dtype=torch.float64)
    _, depth = disp_to_depth(d, 0.1, 100.0)
    torch.testing.assert_close(depth_to_disp(depth, 0.1, 100.0), d)
    _, r_depth = ref.disp_to_depth(d, 0.1, 100.0)
    torch.testing.assert_close(depth, r_depth, rtol=0, atol=0)


def test_axis_angle_of_known_rotation():
    # a quarter turn about +z sends x to y
    T = transformation_from_parameters(torch.tensor([[0.0, 0.0, math.pi / 2]]), torch.tensor([[1.0, 2.0, 3.0]]))
    expected_R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(T[0, :3, :3], expected_R, atol=1e-6, rtol=0)
    torch.testing.assert_close(T[0, :3, 3], torch.tensor([1.0, 2.0, 3.0]))
    torch.testing.assert_close(T[0, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]))


@pytest.mark.parametrize("scale", [1e-4, 1e-2, 1e-1, 1.0])
@pytest.mark.parametrize("invert", [False, True])
def test_transformation_matches_monodepth2(scale, invert):
    aa = torch.randn(16, 1, 3) * scale
    t = torch.randn(16, 1, 3) * scale
    ours = transformation_from_parameters(aa, t, invert=invert)
    theirs = ref.transformation_from_parameters(aa, t, invert=invert)
    torch.testing.assert_close(ours, theirs, atol=5e-7, rtol=1e-6)


def test_invert_is_the_inverse():
    aa, t = torch.randn(4, 3) * 0.3, torch.randn(4, 3)
    T = transformation_from_parameters(aa, t)
    Tinv = transformation_from_parameters(aa, t, invert=True)
    torch.testing.assert_close(T @ Tinv, torch.eye(4).expand(4, 4, 4), atol=1e-6, rtol=0)


def test_backproject_project_match_monodepth2():
    B = 2
    Ks, inv_Ks = _K(B)
    depth = torch.rand(B, 1, H, W) * 50 + 1
    T = transformation_from_parameters(torch.randn(B, 3) * 0.02, torch.randn(B, 3) * 0.5)
    rays = pixel_rays(Ks[0], H, W)
    grid = project(backproject(depth, rays), Ks[0], T)
    r_grid = ref.Project3D(B, H, W)(ref.BackprojectDepth(B, H, W)(depth, inv_Ks[0]), Ks[0], T)
    # grid in [-1, 1] units; 1e-5 of the half-width is 1e-3 px
    torch.testing.assert_close(grid, r_grid, atol=2e-5, rtol=1e-5)


def test_project_with_several_sources_equals_one_by_one():
    Ks, _ = _K(2)
    depth = torch.rand(2, 1, H, W) * 20 + 1
    T = torch.stack([transformation_from_parameters(torch.randn(2, 3) * 0.05, torch.randn(2, 3)) for _ in range(3)], 1)
    pts = backproject(depth, pixel_rays(Ks[0], H, W))
    grids = project(pts, Ks[0], T)
    for s in range(3):
        # the sources' rotations are one product side by side, one source alone a narrower one: the
        # same sums in another order (float32 round-off, amplified for points near a source's z = 0)
        torch.testing.assert_close(grids[:, s], project(pts, Ks[0], T[:, s]), rtol=1e-4, atol=1e-5)


def test_project_unproject_round_trip():
    Ks, _ = _K(1)
    depth = torch.rand(1, 1, H, W) * 10 + 1
    grid = project(backproject(depth, pixel_rays(Ks[0], H, W)), Ks[0], torch.eye(4)[None])
    u = (grid[..., 0] / 2 + 0.5) * (W - 1)
    v = (grid[..., 1] / 2 + 0.5) * (H - 1)
    vv, uu = torch.meshgrid(torch.arange(H, dtype=torch.float32), torch.arange(W, dtype=torch.float32), indexing="ij")
    torch.testing.assert_close(u[0], uu, atol=1e-3, rtol=0)
    torch.testing.assert_close(v[0], vv, atol=1e-3, rtol=0)


def test_identity_pose_warps_image_onto_itself():
    Ks, _ = _K(2)
    img = torch.rand(2, 3, H, W)
    depth = torch.rand(2, 1, H, W) * 30 + 1
    grid = project(backproject(depth, pixel_rays(Ks[0], H, W)), Ks[0], torch.eye(4).expand(2, 4, 4))
    # consistent convention: exact identity
    torch.testing.assert_close(warp(img, grid, align_corners=True), img, atol=1e-4, rtol=0)
    # Monodepth2's modern default (W-1 grid, align_corners=False): the interior is a
    # half-pixel-at-the-border stretch, so only the centre pixel is sampled exactly
    default = warp(img, grid)
    assert (default - img).abs().max() > 1e-3
    torch.testing.assert_close(default[..., H // 2 - 1 : H // 2 + 1, W // 2 - 1 : W // 2 + 1].mean(), img[..., H // 2 - 1 : H // 2 + 1, W // 2 - 1 : W // 2 + 1].mean(), atol=0.1, rtol=0)


def test_known_one_pixel_translation():
    """A camera moved by t_x = −z/fx sees every point one pixel further right."""
    Ks, _ = _K(1)
    z = 10.0
    fx = Ks[0][0, 0, 0].item()
    depth = torch.full((1, 1, H, W), z)
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = z / fx  # target point X lands at u + 1 in the source
    grid = project(backproject(depth, pixel_rays(Ks[0], H, W)), Ks[0], T)
    u = (grid[0, ..., 0] / 2 + 0.5) * (W - 1)
    torch.testing.assert_close(u - torch.arange(W, dtype=torch.float32), torch.ones(H, W), atol=1e-3, rtol=0)
    # sampling a horizontal ramp with align_corners=True then reads the next column
    ramp = torch.arange(W, dtype=torch.float32).expand(1, 3, H, W).contiguous()
    out = warp(ramp, grid, align_corners=True)
    torch.testing.assert_close(out[..., :-1], ramp[..., 1:], atol=1e-3, rtol=0)


def test_synthesize_matches_reference_grid_sample():
    B, S = 2, 2
    Ks, inv_Ks = _K(B)
    src = torch.rand(B, S, 3, H, W)
    depth = torch.rand(B, 1, H, W) * 30 + 1
    T = torch.stack([transformation_from_parameters(torch.randn(B, 3) * 0.02, torch.randn(B, 3) * 0.3) for _ in range(S)], 1)
    out = synthesize(src, depth, T, Ks[0], pixel_rays(Ks[0], H, W))
    bp, pj = ref.BackprojectDepth(B, H, W), ref.Project3D(B, H, W)
    for s in range(S):
        grid = pj(bp(depth, inv_Ks[0]), Ks[0], T[:, s])
        expected = torch.nn.functional.grid_sample(src[:, s], grid, padding_mode="border", align_corners=False)
        torch.testing.assert_close(out[:, s], expected, atol=1e-4, rtol=0)


def test_backproject_rejects_bad_shapes():
    Ks, _ = _K(1)
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\)"):
        backproject(torch.rand(1, 2, H, W), pixel_rays(Ks[0], H, W))
    with pytest.raises(ValueError, match="do not match"):
        backproject(torch.rand(1, 1, H, W), pixel_rays(Ks[1], H // 2, W // 2))


def test_gradcheck_projection_and_warp():
    B, h, w = 1, 6, 8
    K = torch.from_numpy(scale_intrinsics(DEFAULT_NORMALISED_K, w, h, 1)[0][0]).double()[None]
    depth = (torch.rand(B, 1, h, w, dtype=torch.float64) * 5 + 2).requires_grad_()
    aa = (torch.randn(B, 3, dtype=torch.float64) * 0.05).requires_grad_()
    t = (torch.randn(B, 3, dtype=torch.float64) * 0.1).requires_grad_()
    img = torch.rand(B, 3, h, w, dtype=torch.float64)

    def fn(depth, aa, t):
        T = transformation_from_parameters(aa, t)
        grid = project(backproject(depth, pixel_rays(K, h, w)), K, T)
        return warp(img, grid)

    assert torch.autograd.gradcheck(fn, (depth, aa, t), atol=1e-5)
