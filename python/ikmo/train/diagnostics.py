"""What a ControlNet run logs besides its loss (``diagnostics: true``): gradient norms per part
and how much the controls change the model's prediction, to see whether and when it opens.

* ``grad_<part>``: the gradient norm of the control encoders' last layers (``encoder_out``),
  their other layers (``encoder``), the trainable copy (``copy``) and the zero-initialised
  output layers (``zero_out``); ``w_zero_out``: those layers' weight norm.
* ``pelvis_ratio_t<T>``: on a fixed probe of validation motions with the whole trajectory given
  (the model card's measurement), the x0 pelvis error with the ControlNet over the error
  without it, at noise level ``T`` (1: the ControlNet changes nothing; the shipped model
  measured 0.99 at t = 900 and 0.93 at t = 500 and 100). Lower is a ControlNet that opened.
"""

from __future__ import annotations

from typing import Any

import torch

from ikmo import kinematics

PARTS = ("encoder_out", "encoder", "copy", "zero_out")


def part_of(name: str) -> str:
    """Which part of a :class:`~ikmo.model.controlnet.MotionControlNet` a parameter belongs to."""
    if name.startswith("zero_out"):
        return "zero_out"
    if name.startswith(("skip", "gate")):
        return "zero_out"
    if name.split(".")[0] in ("traj_encoder", "pose_encoder", "hint_encoder", "feature_encoder", "fuse"):
        return "encoder_out" if ".out." in name or name.startswith("fuse") else "encoder"
    return "copy"


def grad_norms(module: torch.nn.Module) -> dict[str, float]:
    """``grad_<part>`` (after backward) and ``w_zero_out``."""
    sums = dict.fromkeys(PARTS, 0.0)
    weight = 0.0
    for name, p in module.named_parameters():
        if p.grad is not None:
            sums[part_of(name)] += float(p.grad.detach().float().pow(2).sum())
        if name.startswith("zero_out"):
            weight += float(p.detach().float().pow(2).sum())
    return {**{f"grad_{k}": v**0.5 for k, v in sums.items()}, "w_zero_out": weight**0.5}


class ControlProbe:
    """A fixed batch of validation motions, their whole trajectories as controls, fixed noise at
    a few noise levels: the same question asked at every log step."""

    def __init__(self, data: str, text_encoder: Any, control_cfg: Any, schedule: Any, mean: torch.Tensor, std: torch.Tensor,
                 *, motions: int = 32, timesteps: tuple[int, ...] = (100, 500, 900), seed: int = 0) -> None:  # fmt: skip
        import numpy as np

        from ikmo.control import Controls, encoder_inputs
        from ikmo.data.dataset import MotionDataset

        ds = MotionDataset(data, "val", warn=False)
        rng = np.random.default_rng(seed)
        items = [ds.draw(i, rng) for i in range(min(motions, len(ds)))]
        frames = max(int(it["length"]) for it in items)
        x0 = torch.zeros(len(items), frames, ds.skeleton.feature_dim)
        mask = torch.zeros(len(items), frames, dtype=torch.bool)
        for i, it in enumerate(items):
            n = int(it["length"])
            raw = torch.as_tensor(it["motion"][:n]) * torch.from_numpy(ds.std) + torch.from_numpy(ds.mean)
            x0[i, :n] = (raw - mean) / std
            mask[i, :n] = True
        self.skeleton = ds.skeleton.name
        self.mean, self.std = mean, std
        joints = kinematics.recover_from_ric(x0 * std + mean, self.skeleton)
        traj = joints[:, :, 0] * mask[..., None]
        b, t = mask.shape
        controls = Controls(traj, mask.clone(), torch.zeros(b, t, ds.skeleton.n_joints, 3), torch.zeros(b, t, dtype=torch.bool))
        self.inputs = encoder_inputs(controls, ds.skeleton, control_cfg, (mean, std))
        self.traj_mask, self.mask, self.x0 = mask, mask, x0
        self.text = text_encoder.encode([it["caption"] for it in items])
        gen = torch.Generator().manual_seed(seed)
        self.noisy = {
            step: schedule.add_noise(x0, torch.randn(x0.shape, generator=gen), torch.full((b,), step)) * mask[..., None]
            for step in timesteps
        }

    @torch.no_grad()
    def measure(self, base: torch.nn.Module, controlnet: torch.nn.Module) -> dict[str, float]:
        was = controlnet.training
        controlnet.eval()
        device = next(base.parameters()).device
        text, mask = self.text.to(device), self.mask.to(device)
        inputs = {k: v.to(device) for k, v in self.inputs.items()}
        out = {}
        truth = kinematics.recover_from_ric(self.x0 * self.std + self.mean, self.skeleton)[..., 0, :]
        for step, x_t in self.noisy.items():
            t = torch.full((x_t.shape[0],), step, device=device)
            residuals = controlnet(x_t.to(device), t, text, mask, inputs)
            errs = []
            for res in (residuals, None):
                pred = base(x_t.to(device), t, text, mask, residuals=res).float().cpu()
                pelvis = kinematics.recover_from_ric(pred * self.std + self.mean, self.skeleton)[..., 0, :]
                errs.append(float((pelvis - truth).norm(dim=-1)[self.traj_mask].mean()))
            out[f"pelvis_ratio_t{step}"] = errs[0] / max(errs[1], 1e-9)
            out[f"pelvis_err_t{step}"] = errs[0]  # metres, with the ControlNet (errs[1]: the base alone)
        controlnet.train(was)
        return out
