"""The training loop shared by both tasks: deterministic batches, AdamW with warm-up,
checkpoints with the optimizer state (resume gives the same weights as an uninterrupted
run), a progress bar, a CSV (and TensorBoard, if installed) log and a loss plot at the end.
Runs under ``torchrun`` with DistributedDataParallel (gloo on CPU, NCCL on GPU)."""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from tqdm.auto import tqdm

from ikmo import kinematics
from ikmo.control import encoder_inputs, sample_training_controls
from ikmo.data import layout
from ikmo.data.dataset import MotionDataset
from ikmo.diffusion import NoiseSchedule
from ikmo.errors import CheckpointError, NonFiniteError
from ikmo.model import PRESETS, ControlConfig, ModelConfig, MotionControlNet, MotionDenoiser
from ikmo.model.checkpoint import Checkpoint
from ikmo.text import load_text_encoder
from ikmo.train.batches import Sharding, StepBatches
from ikmo.train.config import ConfigError, TrainConfig
from ikmo.train.control_loss import control_position_loss
from ikmo.train.drift import drift_roots
from ikmo.train.state import has_state, load_optimizer_state, optimizer_to_files
from ikmo.utils.atomic import atomic_path

LAST = "last"
FINAL = "final"
#: Consecutive steps with a non-finite loss or gradient after which a run stops. A single one is
#: skipped (no update): one step's NaN at step 2 343 of a speed-augmented run (2026-12-18) went
#: into AdamW's moments and every later checkpoint, 40 minutes of them, was NaN.
MAX_NONFINITE_STEPS = 10


@dataclass
class RunResult:
    """Where a run left its outputs."""

    out: Path
    final: Path
    steps: int
    last_loss: float
    stopped_at: int | None = None  # the step a wall-clock budget or ``stop_at`` stopped the run at (resume to finish)


def _setup_distributed(device: torch.device) -> Sharding:
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1:
        return Sharding()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Sharding(rank=dist.get_rank(), world=dist.get_world_size())


def _device(name: str) -> torch.device:
    if name == "auto":
        if torch.cuda.is_available():
            local = int(os.environ.get("LOCAL_RANK", "0"))
            return torch.device("cuda", local)
        return torch.device("cpu")
    return torch.device(name)


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error over real frames; ``weight [D]`` scales each feature (mean 1 keeps the scale)."""
    m = mask[..., None].to(pred.dtype)
    sq = (pred - target) ** 2 if weight is None else (pred - target) ** 2 * weight
    return (sq * m).sum() / (m.sum() * pred.shape[-1]).clamp(min=1)


def feature_weights(dim: int, root_weight: float) -> torch.Tensor | None:
    """``[D]`` the loss weight of each feature: the root's velocities and height (dims 0-3) ×
    ``root_weight``, normalised to mean 1; None for 1."""
    if root_weight == 1.0:
        return None
    w = torch.ones(dim)
    w[:4] = root_weight
    return w * (dim / w.sum())


def _lr_at(cfg: TrainConfig, step: int) -> float:
    """Linear warm-up, then constant or a cosine decay to ``lr_final_ratio × lr``."""
    warm = min(1.0, (step + 1) / max(1, cfg.warmup))
    if cfg.lr_schedule == "constant" or step < cfg.warmup:
        return cfg.lr * warm
    progress = min(1.0, (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup))
    floor = cfg.lr_final_ratio
    return cfg.lr * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress)))


def _param_groups(module: torch.nn.Module, cfg: TrainConfig) -> list[dict]:
    """The trainable parameters, the ControlNet's output heads (skip and gate) in a group of
    their own at ``head_lr_mult`` times the learning rate (one group when that is 1)."""
    heads, rest = [], []
    for name, p in module.named_parameters():
        if p.requires_grad:
            (heads if cfg.task == "control" and name.startswith(("skip.", "gate.")) else rest).append(p)
    if cfg.head_lr_mult == 1.0 or not heads:  # the module's order, as the optimizer state of older runs has it
        return [{"params": [p for p in module.parameters() if p.requires_grad], "lr_mult": 1.0}]
    return [{"params": rest, "lr_mult": 1.0}, {"params": heads, "lr_mult": cfg.head_lr_mult}]


def _build(cfg: TrainConfig, ds: MotionDataset, text_dim: int):
    """Model parts for the task: (trainable module, frozen base or None, model cfg, control cfg, stats)."""
    skel = ds.skeleton
    if cfg.task == "base":
        if cfg.preset not in PRESETS:
            raise ConfigError(f"preset: expected one of {sorted(PRESETS)}, got {cfg.preset!r}")
        base_cfg = PRESETS[cfg.preset].to_dict()
        base_cfg.update(cfg.model)
        base_cfg.update(feature_dim=skel.feature_dim, skeleton=skel.name, text_dim=text_dim, max_frames=ds.max_frames)
        model_cfg = ModelConfig.from_dict(base_cfg)
        return MotionDenoiser(model_cfg), None, model_cfg, None, torch.from_numpy(ds.mean), torch.from_numpy(ds.std)
    if not cfg.base:
        raise ConfigError("the control task needs --base, a trained base checkpoint")
    base_ckpt = Checkpoint.load(cfg.base)
    model_cfg = base_ckpt.model_cfg
    if model_cfg.feature_dim != skel.feature_dim:
        raise CheckpointError(
            f"{cfg.base}: the base model has {model_cfg.feature_dim}-dim features but {ds.root} has {skel.feature_dim}"
        )
    control_cfg = ControlConfig.from_dict(cfg.control)
    base = base_ckpt.denoiser.eval()
    for p in base.parameters():
        p.requires_grad_(False)
    net = MotionControlNet.from_denoiser(base, control_cfg, skel.n_joints)
    return net, base, model_cfg, control_cfg, base_ckpt.mean, base_ckpt.std


def train(cfg: TrainConfig, *, progress: bool = True, on_save: Callable[[int, Path], None] | None = None) -> RunResult:
    """Run (or resume) the training described by ``cfg``; ``on_save(step, folder)`` is called
    after each checkpoint is written (the GPU recipe copies the weights out as it goes)."""
    device = _device(cfg.device)
    sharding = _setup_distributed(device)
    main = sharding.rank == 0
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)

    packed = Path(cfg.data).is_file()  # an `ikmo data pack` file: captions come embedded
    ds = MotionDataset.from_pack(cfg.data) if packed else MotionDataset(cfg.data, "train", warn=main)
    if cfg.generated_captions > 0 and not any(ds.generated_captions(i) for i in range(len(ds))):
        where = ("is a pack, which holds the clips' own captions only" if packed else
                 f"has no {layout.GENERATED_TEXT_DIR}/ for its training clips (run `ikmo data captions` on it)")
        raise ConfigError(f"generated_captions: a share of {cfg.generated_captions} should be captions written from the motion, "
                          f"but {cfg.data} {where}")
    encoder = None if packed else load_text_encoder("minilm")
    if ds.text_embeddings is not None:
        table, text_name = ds.text_embeddings, ds.text_encoder
    else:
        assert encoder is not None
        generated = cfg.generated_captions > 0
        captions = sorted({c for i in range(len(ds)) for c in (*ds.captions(i), *(ds.generated_captions(i) if generated else ()))})
        table, text_name = dict(zip(captions, encoder.encode(captions), strict=True)), encoder.name
    if cfg.diagnostics and encoder is None:
        raise ConfigError(f"diagnostics: the probe reads a dataset folder's val split with the text encoder, not a pack ({cfg.data})")
    torch.manual_seed(cfg.seed)  # initial weights
    module, base, model_cfg, control_cfg, mean, std = _build(cfg, ds, int(next(iter(table.values())).shape[-1]))
    if model_cfg.text_encoder != text_name:
        raise ConfigError(f"the model uses the {model_cfg.text_encoder!r} text encoder, the captions are embedded with {text_name!r}")
    skel = ds.skeleton
    mean_np, std_np = mean.numpy(), std.numpy()
    renorm = not (np.allclose(mean_np, ds.mean) and np.allclose(std_np, ds.std))

    module.to(device)
    if base is not None:
        base.to(device)
    trainable = [p for p in module.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(
        _param_groups(module, cfg), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=device.type in ("cpu", "cuda")
    )
    start = 0
    last_dir = out / LAST
    if has_state(last_dir):
        resumed = Checkpoint.load(last_dir)
        target = resumed.controlnet if cfg.task == "control" else resumed.denoiser
        if target is None:
            raise CheckpointError(f"{last_dir}: cannot resume a {cfg.task} run from a {resumed.kind} checkpoint")
        module.load_state_dict(target.state_dict())
        start, _ = load_optimizer_state(last_dir, optimizer)
        if main:
            print(f"resuming {out} from step {start}")
    wrapped = DistributedDataParallel(module) if sharding.world > 1 else module

    schedule = NoiseSchedule.named(model_cfg.noise_schedule, model_cfg.diffusion_steps)
    end = min(cfg.steps, cfg.stop_at) if cfg.stop_at > 0 else cfg.steps
    speed = None
    if cfg.speed_augment:
        if skel.name != "humanml3d" or kinematics.backend() != "rust":
            raise ConfigError(f"speed_augment: re-timing needs HumanML3D features and the Rust kinematics core "
                              f"(here {skel.name!r}, backend {kinematics.backend()!r})")
        speed = (cfg.speed_augment[0], cfg.speed_augment[1])
    batches = StepBatches(ds, cfg.batch_size, cfg.seed, sharding, start, end, cfg.generated_captions, speed, cfg.speed_share)
    loader = torch.utils.data.DataLoader(
        batches, batch_size=None, shuffle=False, num_workers=cfg.num_workers, persistent_workers=False
    )
    log_path = out / "log.csv"
    log_rows: list[dict] = []
    if main and log_path.exists() and start > 0:
        with log_path.open() as f:
            log_rows = [r for r in csv.DictReader(f) if int(r["step"]) < start]
    tb = None
    if main:
        try:
            from torch.utils.tensorboard import SummaryWriter

            tb = SummaryWriter(str(out / "tensorboard"))
        except ImportError:
            tb = None
    use_bf16 = bf16_wanted(cfg.bf16, device)
    autocast = torch.autocast(device.type, dtype=torch.bfloat16) if use_bf16 and device.type in ("cpu", "cuda") else nullcontext()
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True  # fp32 parts of the step on tensor cores
    if use_bf16 and device.type == "cpu" and main and not cpu_has_bf16():
        print(f"warning: bf16 autocast is emulated on this CPU ({torch.backends.cpu.get_cpu_capability()}, no AVX512-BF16 "
              "or AMX): a control step at batch 16 took 13 s instead of 0.9 s in fp32 here; pass --no-bf16")
    bar = tqdm(total=end, initial=start, desc=f"train {cfg.task}", disable=not (progress and main), dynamic_ncols=True)
    module.train()
    running, last_loss, t0 = 0.0, float("nan"), time.time()
    logged_steps = nonfinite = skipped = 0  # finite steps since the last log row; non-finite ones in a row, in all
    frames, t_log = 0, time.time()  # real (unpadded) training frames since the last log row, and when it was
    stopped_at: int | None = None

    def save(step: int, folder: Path) -> None:
        ckpt = Checkpoint(
            model_cfg,
            base if base is not None else module,
            mean,
            std,
            control_cfg,
            module if cfg.task == "control" else None,
            meta={"task": cfg.task, "step": step, "data": str(cfg.data), "train": cfg.to_dict(), "base": cfg.base},
        )
        ckpt.save(folder, extra=optimizer_to_files(optimizer, step, cfg.to_dict()))
        if on_save is not None:
            on_save(step, folder)

    mean_d, std_d = mean.float().to(device), std.float().to(device)
    weights = feature_weights(model_cfg.feature_dim, cfg.root_loss_weight) if cfg.task == "control" else None
    weights = None if weights is None else weights.to(device)
    extra_log: dict[str, float] = {}
    step = start
    probe = None  # the diagnostics' fixed validation batch, made on first use
    for batch in loader:
        step = int(batch["step"])
        torch.manual_seed(cfg.seed * 7919 + step * 13 + sharding.rank)  # dropout
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step * 101 + sharding.rank)
        x0 = batch["motion"]
        if renorm:
            x0 = (x0 * torch.from_numpy(ds.std) + torch.from_numpy(ds.mean) - mean) / std
        mask = batch["mask"]
        b = x0.shape[0]
        lo, hi = (cfg.timesteps[0], min(cfg.timesteps[1], schedule.steps)) if cfg.timesteps else (0, schedule.steps)
        t = torch.randint(lo, hi, (b,), generator=gen)
        noise = torch.randn(x0.shape, generator=gen)
        noised = x0 if cfg.drift_augment == 0 else drift_roots(x0, batch["length"], mean, std, cfg.drift_augment, gen)
        x_t = schedule.add_noise(noised, noise, t) * mask[..., None]
        keep = torch.rand(b, generator=gen) >= model_cfg.text_drop_prob
        text = torch.stack([table[c] for c in batch["caption"]])
        x0, x_t, t, keep, text, mask_d = (v.to(device) for v in (x0, x_t, t, keep, text, mask))
        for group in optimizer.param_groups:
            group["lr"] = _lr_at(cfg, step) * group["lr_mult"]
        with autocast:
            if cfg.task == "base":
                pred = wrapped(x_t, t, text, mask_d, text_keep=keep)
            else:
                raw = (batch["motion"] * torch.from_numpy(ds.std) + torch.from_numpy(ds.mean)).numpy()
                joints = _recover_joints(raw, skel)
                controls = sample_training_controls(joints, batch["length"], control_cfg, gen)
                inputs = {k: v.to(device) for k, v in encoder_inputs(controls, skel, control_cfg, (mean, std)).items()}
                residuals = wrapped(x_t, t, text, mask_d, inputs, text_keep=keep)
                pred = base(x_t, t, text, mask_d, text_keep=keep, residuals=residuals)
            loss = _masked_mse(pred.float(), x0, mask_d, weights)
            if cfg.task == "control" and (cfg.traj_loss > 0 or cfg.pose_loss > 0 or cfg.keyframe_kink_loss > 0):
                features = pred.float() * std_d + mean_d
                terms = control_position_loss(features, joints.to(device), controls.to(device), mask_d, skel, cfg.keyframe_kink_frame)
                loss = loss + cfg.traj_loss * terms.traj + cfg.pose_loss * terms.pose + cfg.keyframe_kink_loss * terms.keyframe_kink
                for key, value in (("loss_traj", terms.traj), ("loss_pose", terms.pose), ("loss_keyframe_kink", terms.keyframe_kink)):
                    extra_log[key] = extra_log.get(key, 0.0) + float(value.detach())
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        diagnose = cfg.diagnostics and cfg.task == "control" and main and (step + 1) % cfg.log_every == 0
        if diagnose:
            from ikmo.train import diagnostics

            found = diagnostics.grad_norms(module)
            if probe is None:
                probe = diagnostics.ControlProbe(cfg.data, encoder, control_cfg, schedule, mean, std, seed=cfg.seed)
            found |= probe.measure(base, module)
        grad_norm = torch.nn.utils.clip_grad_norm_(trainable, cfg.grad_clip if cfg.grad_clip > 0 else math.inf)
        step_loss = float(loss.detach())
        if math.isfinite(step_loss) and bool(torch.isfinite(grad_norm)):
            optimizer.step()
            nonfinite = 0
            last_loss = step_loss
            running += step_loss
            logged_steps += 1
        else:
            nonfinite += 1
            skipped += 1
            clips = [ds.ids[int(i)] for i in batches.indices(step)]
            print(f"warning: step {step}: loss {step_loss}, gradient norm {float(grad_norm)}: not finite, step skipped "
                  f"(clips {', '.join(clips)})")
            if nonfinite >= MAX_NONFINITE_STEPS:
                raise NonFiniteError(f"training {out}: {nonfinite} steps in a row up to step {step} had a non-finite loss or "
                                     f"gradient; the last saved state ({last_dir}) has only finite weights")
        frames += int(mask.sum()) * sharding.world
        done = step + 1
        if main:
            bar.update(1)
            bar.set_postfix(loss=f"{last_loss:.4f}")
            if done % cfg.log_every == 0 or done == cfg.steps:
                n = (done % cfg.log_every) or cfg.log_every
                now = time.time()
                row = {"step": done, "loss": running / logged_steps if logged_steps else float("nan"),
                       "lr": _lr_at(cfg, step), "seconds": round(now - t0, 2),
                       "frames_per_s": round(frames / max(now - t_log, 1e-9), 1), "skipped_steps": skipped}  # fmt: skip
                logged_steps = 0
                frames, t_log = 0, now
                if diagnose:
                    row |= {k: round(v, 6) for k, v in found.items()}
                row |= {k: round(v / n, 6) for k, v in extra_log.items()}
                log_rows.append(row)
                running = 0.0
                extra_log.clear()
                if tb is not None:
                    tb.add_scalar("loss", row["loss"], done)
                _write_csv(log_path, log_rows)
            if done % cfg.save_every == 0 or done == end:
                save(done, last_dir)
        if done < end and _budget_spent(cfg, t0, sharding, device):
            if main:
                save(done, last_dir)
                _write_csv(log_path, log_rows)
                print(f"budget of {cfg.budget:.0f} s reached after step {done} of {cfg.steps}; the same command resumes")
            stopped_at = done
            break
    bar.close()
    final = out / FINAL
    if main and end == cfg.steps and stopped_at is None:
        Checkpoint.load(last_dir).save(final)  # the weights alone, without the optimizer state
    if main:
        (out / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
        _plot_loss(log_rows, out / "loss.png", cfg.task)
        if tb is not None:
            tb.close()
    if sharding.world > 1:
        _check_in_sync(module, sharding)
    if stopped_at is None and end < cfg.steps:
        stopped_at = end  # stop_at: resumable, not finished
    return RunResult(out=out, final=final, steps=cfg.steps, last_loss=last_loss, stopped_at=stopped_at)


def _recover_joints(raw: np.ndarray, skel) -> torch.Tensor:
    """Joints of de-normalised features: the Rust kernel, or the torch twin where it is not built."""
    if kinematics.backend() == "rust":
        return torch.from_numpy(kinematics.recover_joints(raw, n_joints=skel.n_joints))
    return kinematics.recover_from_ric(torch.from_numpy(raw), skel)


def bf16_wanted(setting: bool | str, device: torch.device) -> bool:
    """``TrainConfig.bf16`` on ``device``: "auto" is on only where bfloat16 is native."""
    if setting != "auto":
        return bool(setting)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return device.type == "cpu" and cpu_has_bf16()


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX); elsewhere torch emulates it, slowly."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return torch.backends.cpu.get_cpu_capability() not in ("DEFAULT", "AVX2")
    return any(f in flags for f in (" avx512_bf16", " amx_bf16"))


def _budget_spent(cfg: TrainConfig, t0: float, sharding: Sharding, device: torch.device) -> bool:
    """Whether the wall-clock budget is used up; under DDP every rank gets rank 0's answer, so
    all stop after the same step."""
    if cfg.budget <= 0:
        return False
    flag = torch.tensor([float(time.time() - t0 >= cfg.budget)], device=device)
    if sharding.world > 1:
        dist.broadcast(flag, src=0)
    return bool(flag.item())


def _check_in_sync(module: torch.nn.Module, sharding: Sharding) -> None:
    """All ranks must end with the same weights (DDP keeps them in lockstep); fail loudly if not."""
    checksum = torch.stack([p.detach().double().sum() for p in module.parameters()]).sum().view(1)
    gathered = [torch.zeros_like(checksum) for _ in range(sharding.world)]
    dist.all_gather(gathered, checksum)
    if any(not torch.equal(g, gathered[0]) for g in gathered):
        raise RuntimeError(f"distributed ranks ended with different weights: {[float(g) for g in gathered]}")
    if sharding.rank == 0:
        print(f"all {sharding.world} ranks in sync (weight checksum {float(checksum):.6f})")
    dist.barrier()


def _write_csv(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        extra = sorted({k for r in rows for k in r} - {"step", "loss", "lr", "seconds"})  # throughput, diagnostics
        writer = csv.DictWriter(f, fieldnames=["step", "loss", "lr", "seconds", *extra])
        writer.writeheader()
        writer.writerows(rows)


def _plot_loss(rows: list[dict], path: Path, task: str) -> None:
    if not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [int(r["step"]) for r in rows]
    losses = [float(r["loss"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(steps, losses, color="#5b3fa0")
    ax.set_xlabel("step")
    ax.set_ylabel("masked MSE on x0")
    ax.set_yscale("log")
    ax.set_title(f"ikmo {task} training")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
