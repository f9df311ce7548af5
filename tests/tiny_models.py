"""Tiny random-weight depth models built from configs and saved the way a checkpoint is
(``save_pretrained`` / MoGe's ``model.pt``), so the adapters load them through the same path as a user's
weights. A plain module (``from tiny_models import ...``), found through pyproject's ``pythonpath``."""
from __future__ import annotations

from pathlib import Path

#: the processors resize to this (a multiple of 14, the DINOv2 patch)
SIDE = 56


def _dinov2_backbone():
    from transformers import Dinov2Config

    return Dinov2Config(hidden_size=32, num_hidden_layers=4, num_attention_heads=2, intermediate_size=64,
                        image_size=SIDE, patch_size=14, out_features=["stage1", "stage2", "stage3", "stage4"],
                        reshape_hidden_states=False)


def _spread_head(model, head, seed: int) -> None:
    """Random weights large enough that the prediction varies over the image (a default-initialised tiny
    head predicts nearly a constant), and a positive bias so that a ReLU head gives positive output."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in head.named_parameters():
            if name.endswith("weight"):
                p.copy_(torch.randn(p.shape, generator=g) * (1.5 / max(1, p[0].numel()) ** 0.5))
            else:
                p.fill_(0.5)


def depth_anything(folder: Path, metric: bool = False, max_depth: int = 2, seed: int = 0) -> Path:
    """A Depth Anything (v2 layout) with a 4-layer, 32-wide DINOv2 backbone, relative (disparity) or metric."""
    import torch
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, DPTImageProcessor

    cfg = DepthAnythingConfig(backbone_config=_dinov2_backbone(), reassemble_hidden_size=32,
                              neck_hidden_sizes=[8, 16, 32, 32], fusion_hidden_size=16, head_hidden_size=8,
                              patch_size=14, depth_estimation_type="metric" if metric else "relative",
                              max_depth=max_depth)
    torch.manual_seed(seed)
    m = DepthAnythingForDepthEstimation(cfg).eval()
    _spread_head(m, m.head, seed)
    if metric:  # sigmoid * max_depth: keep the pre-sigmoid values near 0 so the depth spans the range
        with torch.no_grad():
            m.head.conv3.bias.fill_(0.0)
    m.save_pretrained(folder)
    DPTImageProcessor(size={"height": SIDE, "width": SIDE}, keep_aspect_ratio=True,
                      ensure_multiple_of=14).save_pretrained(folder)
    return Path(folder)


def dpt(folder: Path, seed: int = 0) -> Path:
    """A DPT (ViT backbone, MiDaS-style relative inverse depth), 4 layers, 32 wide."""
    import torch
    from transformers import DPTConfig, DPTForDepthEstimation, DPTImageProcessor

    cfg = DPTConfig(hidden_size=32, num_hidden_layers=4, num_attention_heads=2, intermediate_size=64,
                    image_size=64, patch_size=16, backbone_out_indices=[0, 1, 2, 3],
                    neck_hidden_sizes=[8, 16, 32, 32], fusion_hidden_size=16, reassemble_factors=[4, 2, 1, 0.5])
    torch.manual_seed(seed)
    m = DPTForDepthEstimation(cfg).eval()
    _spread_head(m, m.head, seed)
    m.save_pretrained(folder)
    # square input, as Intel/dpt-large's processor (its ViT reshapes the tokens to a square grid)
    DPTImageProcessor(size={"height": 64, "width": 64}, keep_aspect_ratio=False).save_pretrained(folder)
    return Path(folder)


def prompt_depth_anything(folder: Path, seed: int = 0) -> Path:
    """A Prompt Depth Anything with the tiny DINOv2 backbone (its output is rescaled to the prompt's range)."""
    import torch
    from transformers import (PromptDepthAnythingConfig, PromptDepthAnythingForDepthEstimation,
                              PromptDepthAnythingImageProcessor)

    cfg = PromptDepthAnythingConfig(backbone_config=_dinov2_backbone(), reassemble_hidden_size=32,
                                    neck_hidden_sizes=[8, 16, 32, 32], fusion_hidden_size=16, head_hidden_size=8,
                                    patch_size=14)
    torch.manual_seed(seed)
    m = PromptDepthAnythingForDepthEstimation(cfg).eval()
    _spread_head(m, m.head, seed)
    m.save_pretrained(folder)
    PromptDepthAnythingImageProcessor(size={"height": SIDE, "width": SIDE}, keep_aspect_ratio=True,
                                      ensure_multiple_of=14).save_pretrained(folder)
    return Path(folder)


def _moge_stack(dims, out):
    return dict(dim_in=dims, dim_out=[None] * (len(dims) - 1) + [out], dim_res_blocks=dims,
                num_res_blocks=[0, 1, 1, 1, 0], res_block_in_norm="none", res_block_hidden_norm="none",
                resamplers=["conv_transpose", "conv_transpose", "conv_transpose", "bilinear"])


def moge(path: Path, version: str = "v2", metric: bool = True, seed: int = 0) -> Path:
    """A MoGe checkpoint file (``model.pt``: ``model_config`` + ``model``) with the smallest backbone MoGe
    has (DINOv2 ViT-S/14, random weights) and a few-channel neck and heads; v2 with or without the metric
    scale head, or v1."""
    import torch

    torch.manual_seed(seed)
    if version == "v2":
        from moge.model.v2 import MoGeModel

        dims = [32, 16, 16, 8, 8]
        cfg = dict(encoder=dict(backbone="dinov2_vits14", intermediate_layers=4, dim_out=32),
                   neck=dict(_moge_stack([34, 2, 2, 2, 2], None), dim_res_blocks=dims, dim_out=None),
                   points_head=_moge_stack(dims, 3), mask_head=_moge_stack(dims, 1),
                   remap_output="exp", num_tokens_range=[60, 120])
        if metric:
            cfg["scale_head"] = dict(dims=[384, 32, 1])
        m = MoGeModel(**cfg).eval()
        with torch.no_grad():
            m.mask_head.output_blocks[-1].bias.fill_(4.0)  # the mask keeps (almost) every pixel
    else:
        from moge.model.v1 import MoGeModel

        cfg = dict(encoder="dinov2_vits14", intermediate_layers=4, dim_proj=32, dim_upsample=[32, 32, 32],
                   last_conv_channels=8, res_block_norm="layer_norm", num_tokens_range=[60, 120])
        m = MoGeModel(**cfg).eval()
        with torch.no_grad():
            m.head.output_block[1][-1].bias.fill_(4.0)  # mask logit
            m.head.output_block[0][-1].bias.copy_(torch.tensor([0.0, 0.0, 1.0]))  # points: positive z
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model_config": cfg, "model": m.state_dict()}, path)
    return path


def da3(folder: Path, model_name: str = "da3-small", seed: int = 0) -> Path:
    """A Depth Anything 3 preset (the smallest, ``da3-small``: ViT-S/14, DualDPT head) with random weights, saved
    as ``DepthAnything3.save_pretrained`` writes it (``PyTorchModelHubMixin``, depth_anything_3/api.py):
    ``config.json`` with the preset name and ``model.safetensors`` with the network's weights under ``model.``."""
    import json

    import torch
    from safetensors.torch import save_model

    from depth_anything_3.cfg import create_object, load_config
    from depth_anything_3.registry import MODEL_REGISTRY

    torch.manual_seed(seed)
    net = create_object(load_config(MODEL_REGISTRY[model_name]))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps({"model_name": model_name}))
    holder = torch.nn.Module()  # DepthAnything3 (an nn.Module) holds the network as .model
    holder.model = net
    save_model(holder, str(folder / "model.safetensors"))  # what the mixin's save_pretrained calls
    return folder


def mask2former(folder: Path, seed: int = 0) -> Path:
    """A Mask2Former with a one-block-per-stage, 16-wide Swin backbone, 8 queries and the classes cup, box and
    dining table, with its image processor (shortest edge 64, sides multiples of 32)."""
    import torch
    from transformers import (Mask2FormerConfig, Mask2FormerForUniversalSegmentation, Mask2FormerImageProcessorPil,
                              SwinConfig)

    backbone = SwinConfig(image_size=64, embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4,
                          out_features=["stage1", "stage2", "stage3", "stage4"])
    labels = {0: "cup", 1: "box", 2: "dining table"}
    config = Mask2FormerConfig(backbone_config=backbone, hidden_dim=32, feature_size=32, mask_feature_size=32,
                               num_queries=8, encoder_layers=1, decoder_layers=2, encoder_feedforward_dim=64,
                               dim_feedforward=64, num_attention_heads=2, num_labels=3, id2label=labels,
                               label2id={v: k for k, v in labels.items()}, common_stride=4)
    torch.manual_seed(seed)
    Mask2FormerForUniversalSegmentation(config).eval().save_pretrained(folder)
    Mask2FormerImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 128}, size_divisor=32).save_pretrained(folder)
    return folder
