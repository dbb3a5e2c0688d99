"""Tiny random-initialised transformers models saved as ``hf:`` / ``sam:`` folders, for tests.

Each builder makes the model from a minimal config (seeded), saves it and its processor with
``save_pretrained`` into ``folder`` and returns the folder. Nothing is downloaded.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping


def _save(model, processor, folder: str | os.PathLike) -> Path:
    from transformers.utils import logging

    logging.disable_progress_bar()
    try:
        model.save_pretrained(str(folder))
        processor.save_pretrained(str(folder))
    finally:
        logging.enable_progress_bar()
    return Path(folder)


def tiny_segformer(folder: str | os.PathLike, id2label: Mapping[int, str], *, size_px: int = 64, seed: int = 0) -> Path:
    """A two-stage SegFormer (8 / 16 channels) whose processor resizes to ``size_px`` squares."""
    import torch
    from transformers import SegformerConfig, SegformerForSemanticSegmentation, SegformerImageProcessor

    torch.manual_seed(seed)
    config = SegformerConfig(num_encoder_blocks=2, depths=[1, 1], sr_ratios=[2, 1], hidden_sizes=[8, 16],
                             patch_sizes=[7, 3], strides=[4, 2], num_attention_heads=[1, 1], mlp_ratios=[2, 2],
                             decoder_hidden_size=16, id2label=dict(id2label),
                             label2id={v: k for k, v in dict(id2label).items()})
    processor = SegformerImageProcessor(size={"height": size_px, "width": size_px})
    return _save(SegformerForSemanticSegmentation(config).eval(), processor, folder)


def tiny_mask2former(folder: str | os.PathLike, id2label: Mapping[int, str], *, num_queries: int = 6, seed: int = 0) -> Path:
    """A Mask2Former with a one-block-per-stage Swin backbone and 32-channel decoders."""
    import torch
    from transformers import Mask2FormerConfig, Mask2FormerForUniversalSegmentation, Mask2FormerImageProcessor

    torch.manual_seed(seed)
    config = Mask2FormerConfig(
        backbone_config=dict(model_type="swin", embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4,
                             image_size=64, out_features=["stage1", "stage2", "stage3", "stage4"]),
        hidden_dim=32, mask_feature_size=32, feature_size=32, encoder_feedforward_dim=32, dim_feedforward=32,
        encoder_layers=1, decoder_layers=2, num_queries=num_queries, num_attention_heads=2, common_stride=4,
        id2label=dict(id2label), label2id={v: k for k, v in dict(id2label).items()})
    processor = Mask2FormerImageProcessor(size={"shortest_edge": 64, "longest_edge": 128}, size_divisor=32)
    return _save(Mask2FormerForUniversalSegmentation(config).eval(), processor, folder)


def tiny_sam(folder: str | os.PathLike, *, image_px: int = 256, seed: int = 0) -> Path:
    """A SAM with a two-layer 32-channel ViT at ``image_px`` input."""
    import torch
    from transformers import SamConfig, SamImageProcessor, SamModel, SamProcessor

    torch.manual_seed(seed)
    config = SamConfig(
        vision_config=dict(hidden_size=32, output_channels=32, num_hidden_layers=2, num_attention_heads=2,
                           image_size=image_px, patch_size=16, window_size=4, global_attn_indexes=[1], mlp_dim=64,
                           num_pos_feats=16),
        prompt_encoder_config=dict(hidden_size=32, image_size=image_px, patch_size=16, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=32, mlp_dim=64, num_hidden_layers=2, num_attention_heads=2, iou_head_hidden_dim=32))
    low = image_px // 4
    processor = SamProcessor(image_processor=SamImageProcessor(
        size={"longest_edge": image_px}, pad_size={"height": image_px, "width": image_px},
        mask_size={"longest_edge": low}, mask_pad_size={"height": low, "width": low}))
    return _save(SamModel(config).eval(), processor, folder)


def tiny_sam2(folder: str | os.PathLike, *, image_px: int = 256, seed: int = 0) -> Path:
    """A SAM 2 with a five-block Hiera backbone (16..128 channels) at ``image_px`` input."""
    import torch
    from transformers import Sam2Config, Sam2ImageProcessor, Sam2Model, Sam2Processor

    torch.manual_seed(seed)
    s = image_px // 4
    config = Sam2Config(
        vision_config=dict(
            backbone_config=dict(model_type="sam2_hiera_det_model", hidden_size=16, num_attention_heads=1,
                                 image_size=[image_px, image_px], blocks_per_stage=[1, 1, 2, 1],
                                 embed_dim_per_stage=[16, 32, 64, 128], num_attention_heads_per_stage=[1, 1, 1, 1],
                                 window_size_per_stage=[4, 4, 4, 4], global_attention_blocks=[3],
                                 window_positional_embedding_background_size=[4, 4]),
            backbone_channel_list=[128, 64, 32, 16], backbone_feature_sizes=[[s, s], [s // 2, s // 2], [s // 4, s // 4]],
            fpn_hidden_size=32),
        prompt_encoder_config=dict(hidden_size=32, image_size=image_px, patch_size=16, mask_input_channels=4),
        mask_decoder_config=dict(hidden_size=32, mlp_dim=64, num_attention_heads=2, iou_head_hidden_dim=32))
    processor = Sam2Processor(image_processor=Sam2ImageProcessor(size={"height": image_px, "width": image_px},
                                                                 mask_size={"height": s, "width": s}))
    return _save(Sam2Model(config).eval(), processor, folder)


def tiny_oneformer(folder: str | os.PathLike, id2label: Mapping[int, str], *, num_queries: int = 6, seed: int = 0) -> Path:
    """A OneFormer (one-block Swin, one-layer text encoder) with a CLIP tokenizer of a few words."""
    import json

    import torch
    from transformers import CLIPTokenizer, OneFormerConfig, OneFormerForUniversalSegmentation, OneFormerImageProcessor, OneFormerProcessor

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    words = ["the", "task", "is", "panoptic", "semantic", "instance", "a", "photo", "with"]
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in sorted(set("".join(words))):
        vocab.setdefault(c, len(vocab))
        vocab.setdefault(c + "</w>", len(vocab))
    for w in words:
        vocab.setdefault(w + "</w>", len(vocab))
    (folder / "vocab.json").write_text(json.dumps(vocab))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    tokenizer = CLIPTokenizer(str(folder / "vocab.json"), str(folder / "merges.txt"))
    torch.manual_seed(seed)
    names = dict(id2label)
    config = OneFormerConfig(
        backbone_config=dict(model_type="swin", embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 1, 1], window_size=4,
                             image_size=64, out_features=["stage1", "stage2", "stage3", "stage4"]),
        num_queries=num_queries, text_encoder_width=32, text_encoder_num_layers=1, text_encoder_vocab_size=len(vocab),
        text_encoder_context_length=16, task_seq_len=16, text_encoder_n_ctx=4, conv_dim=32, mask_dim=32, hidden_dim=32,
        encoder_feedforward_dim=32, encoder_layers=1, decoder_layers=2, num_attention_heads=2, dim_feedforward=32,
        query_dec_layers=1, id2label=names, label2id={v: k for k, v in names.items()})
    metadata = {**{str(k): v for k, v in names.items()}, "thing_ids": sorted(names), "class_names": [names[k] for k in sorted(names)]}
    processor = OneFormerProcessor(
        image_processor=OneFormerImageProcessor(size={"shortest_edge": 64, "longest_edge": 128}, num_text=2,
                                                class_info_file=None, repo_path=None, metadata=metadata),
        tokenizer=tokenizer, max_seq_length=16, task_seq_length=16)
    return _save(OneFormerForUniversalSegmentation(config).eval(), processor, folder)
