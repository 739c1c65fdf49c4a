"""An independent restatement of Monodepth2's published definitions: the tests' oracle (``tests/``
import it as ``bench.monodepth2_ref``) and the ``md2-style`` yardstick of ``bench/train_step.py``
and ``bench/gpu.py`` on machines without a Monodepth2 checkout.

Written in the straightforward form of Monodepth2's ``layers.py`` / ``trainer.py`` (separate pools,
4×4 matrix products, per-frame back-projection, per-scale identity losses) so the optimised code in
``depthbins`` can be compared against it on random inputs.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def disp_to_depth(disp, min_depth, max_depth):
    min_disp, max_disp = 1 / max_depth, 1 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp
    return scaled, 1 / scaled


def rot_from_axisangle(vec):
    angle = torch.norm(vec, 2, 2, True)
    axis = vec / (angle + 1e-7)
    ca, sa = torch.cos(angle), torch.sin(angle)
    C = 1 - ca
    x, y, z = (axis[..., i].unsqueeze(1) for i in range(3))
    rot = torch.zeros((vec.shape[0], 4, 4), dtype=vec.dtype, device=vec.device)
    rot[:, 0, 0] = torch.squeeze(x * x * C + ca)
    rot[:, 0, 1] = torch.squeeze(x * y * C - z * sa)
    rot[:, 0, 2] = torch.squeeze(z * x * C + y * sa)
    rot[:, 1, 0] = torch.squeeze(x * y * C + z * sa)
    rot[:, 1, 1] = torch.squeeze(y * y * C + ca)
    rot[:, 1, 2] = torch.squeeze(y * z * C - x * sa)
    rot[:, 2, 0] = torch.squeeze(z * x * C - y * sa)
    rot[:, 2, 1] = torch.squeeze(y * z * C + x * sa)
    rot[:, 2, 2] = torch.squeeze(z * z * C + ca)
    rot[:, 3, 3] = 1
    return rot


def get_translation_matrix(t):
    T = torch.zeros(t.shape[0], 4, 4, dtype=t.dtype, device=t.device)
    T[:, 0, 0] = T[:, 1, 1] = T[:, 2, 2] = T[:, 3, 3] = 1
    T[:, :3, 3, None] = t.contiguous().view(-1, 3, 1)
    return T


def transformation_from_parameters(axisangle, translation, invert=False):
    R = rot_from_axisangle(axisangle)
    t = translation.clone()
    if invert:
        R = R.transpose(1, 2)
        t *= -1
    T = get_translation_matrix(t)
    return torch.matmul(R, T) if invert else torch.matmul(T, R)


class BackprojectDepth(nn.Module):
    def __init__(self, batch_size, height, width):
        super().__init__()
        xs, ys = np.meshgrid(range(width), range(height), indexing="xy")
        pix = np.stack([xs.reshape(-1), ys.reshape(-1)], 0).astype(np.float32)
        self.pix = torch.cat([torch.from_numpy(pix)[None].repeat(batch_size, 1, 1), torch.ones(batch_size, 1, height * width)], 1)
        self.ones = torch.ones(batch_size, 1, height * width)
        self.B = batch_size

    def forward(self, depth, inv_K):
        self.pix, self.ones = self.pix.to(depth.device), self.ones.to(depth.device)  # (bench/gpu.py runs it on a GPU)
        cam = torch.matmul(inv_K[:, :3, :3], self.pix)
        cam = depth.view(self.B, 1, -1) * cam
        return torch.cat([cam, self.ones], 1)


class Project3D(nn.Module):
    def __init__(self, batch_size, height, width, eps=1e-7):
        super().__init__()
        self.B, self.H, self.W, self.eps = batch_size, height, width, eps

    def forward(self, points, K, T):
        P = torch.matmul(K, T)[:, :3, :]
        cam = torch.matmul(P, points)
        pix = cam[:, :2, :] / (cam[:, 2, :].unsqueeze(1) + self.eps)
        pix = pix.view(self.B, 2, self.H, self.W).permute(0, 2, 3, 1).clone()
        pix[..., 0] /= self.W - 1
        pix[..., 1] /= self.H - 1
        return (pix - 0.5) * 2


class SSIM(nn.Module):
    def __init__(self):
        super().__init__()
        self.pool = nn.AvgPool2d(3, 1)
        self.refl = nn.ReflectionPad2d(1)

    def forward(self, x, y):
        x, y = self.refl(x), self.refl(y)
        mu_x, mu_y = self.pool(x), self.pool(y)
        sigma_x = self.pool(x**2) - mu_x**2
        sigma_y = self.pool(y**2) - mu_y**2
        sigma_xy = self.pool(x * y) - mu_x * mu_y
        n = (2 * mu_x * mu_y + 0.01**2) * (2 * sigma_xy + 0.03**2)
        d = (mu_x**2 + mu_y**2 + 0.01**2) * (sigma_x + sigma_y + 0.03**2)
        return torch.clamp((1 - n / d) / 2, 0, 1)


def get_smooth_loss(disp, img):
    gdx = torch.abs(disp[:, :, :, :-1] - disp[:, :, :, 1:])
    gdy = torch.abs(disp[:, :, :-1, :] - disp[:, :, 1:, :])
    gix = torch.mean(torch.abs(img[:, :, :, :-1] - img[:, :, :, 1:]), 1, keepdim=True)
    giy = torch.mean(torch.abs(img[:, :, :-1, :] - img[:, :, 1:, :]), 1, keepdim=True)
    gdx = gdx * torch.exp(-gix)
    gdy = gdy * torch.exp(-giy)
    return gdx.mean() + gdy.mean()


def compute_reprojection_loss(ssim, pred, target):
    l1 = torch.abs(target - pred).mean(1, True)
    return 0.85 * ssim(pred, target).mean(1, True) + 0.15 * l1


def monodepth2_losses(disps, colors, Ks, inv_Ks, Ts, frame_ids, height, width, min_depth=0.1, max_depth=100.0, smoothness=1e-3,
                      avg_reprojection=False, automask=True):
    """Monodepth2's generate_images_pred + compute_losses (defaults: automask, min reprojection, full-res;
    ``avg_reprojection`` and ``automask=False`` are its ``--avg_reprojection`` and ``--disable_automasking``).

    disps: {scale: (B,1,h,w)}; colors: {(frame, scale): (B,3,h,w)}; Ks/inv_Ks: {scale: (B,4,4)};
    Ts: {frame: (B,4,4)}. Noise is drawn per scale with torch.randn (seed it for a comparison).
    """
    B = disps[0].shape[0]
    bp = BackprojectDepth(B, height, width)
    pj = Project3D(B, height, width)
    ssim = SSIM()
    total = 0
    per_scale = {}
    selections = {}
    for scale in sorted(disps):
        disp = F.interpolate(disps[scale], [height, width], mode="bilinear", align_corners=False)
        _, depth = disp_to_depth(disp, min_depth, max_depth)
        preds = {}
        for f in frame_ids[1:]:
            cam = bp(depth, inv_Ks[0])
            pix = pj(cam, Ks[0], Ts[f])
            preds[f] = F.grid_sample(colors[(f, 0)], pix, padding_mode="border", align_corners=False)
        target = colors[(0, 0)]
        rep = torch.cat([compute_reprojection_loss(ssim, preds[f], target) for f in frame_ids[1:]], 1)
        if avg_reprojection:
            rep = rep.mean(1, keepdim=True)
        if automask:
            ident = torch.cat([compute_reprojection_loss(ssim, colors[(f, 0)], target) for f in frame_ids[1:]], 1)
            if avg_reprojection:
                ident = ident.mean(1, keepdim=True)
            ident = ident + torch.randn(ident.shape, device=ident.device) * 0.00001
            combined = torch.cat((ident, rep), dim=1)
        else:
            combined = rep
        if combined.shape[1] == 1:
            to_opt = combined
        else:
            to_opt, idxs = torch.min(combined, dim=1)
        # where a reprojection won over the identity errors: every pixel without auto-masking
        selections[scale] = idxs > ident.shape[1] - 1 if automask else torch.ones_like(disp[:, 0], dtype=torch.bool)
        loss = to_opt.mean()
        d = disps[scale]
        norm = d / (d.mean(2, True).mean(3, True) + 1e-7)
        loss = loss + smoothness * get_smooth_loss(norm, colors[(0, scale)]) / (2**scale)
        per_scale[scale] = loss
        total = total + loss
    return total / len(disps), per_scale, selections


def monodepth2_rasterise(velo_pts_im, im_shape):
    """Monodepth2's generate_depth_map after projection, in its loop form (Counter over sub2ind)."""
    from collections import Counter

    def sub2ind(matrix_size, row_sub, col_sub):
        m, n = matrix_size
        return row_sub * (n - 1) + col_sub - 1

    depth = np.zeros(im_shape[:2])
    depth[velo_pts_im[:, 1].astype(int), velo_pts_im[:, 0].astype(int)] = velo_pts_im[:, 2]
    inds = sub2ind(depth.shape, velo_pts_im[:, 1], velo_pts_im[:, 0])
    dupe_inds = [item for item, count in Counter(inds).items() if count > 1]
    for dd in dupe_inds:
        pts = np.where(inds == dd)[0]
        x_loc = int(velo_pts_im[pts[0], 0])
        y_loc = int(velo_pts_im[pts[0], 1])
        depth[y_loc, x_loc] = velo_pts_im[pts, 2].min()
    depth[depth < 0] = 0
    return depth
