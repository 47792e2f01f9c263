"""Reference values for the SAM 2.1 image path (sam2 1.1.0, CPU), two fixtures:

1. tests/fixtures/sam2_tiny_frame0.safetensors: the full sam2.1_hiera_t model at
   1024^2 with seeded weights on frame 1 of OTB Crossing, prompted with its ground
   truth box exactly as SAM2VideoPredictor prompts the first frame: image features,
   the no-memory feature, all 4 decoder outputs, the forward() selections, the
   post-processed mask's box at frame size (hole filling off).
2. tests/fixtures/sam2_micro.pt + sam2_micro_expected.safetensors: a micro SAM 2.1
   (same architecture, tiny widths -- hidden 16, memory 8, trunk 4 -- 256^2 input; 286k
   parameters, most of them the mask decoder's fixed 2048-wide MLPs and 256-wide IoU
   head) saved with
   torch.save({"model": state_dict}) exactly as the official checkpoints are, and
   its outputs, so the .pt reader is tested on a real PyTorch file.

    /work/venv/sam2ref/bin/python tools/fixtures_sam2.py
"""
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import seeded  # noqa: E402

FIX = os.path.join(HERE, "../tests/fixtures")
SEED = 2024
torch.set_grad_enabled(False)
GT_BOX = (205.0, 151.0, 17.0, 50.0)  # Crossing frame 1, x,y,w,h on 360x240


def box_points(model, box, w, h):
    x, y, bw, bh = box
    pts = torch.tensor([[[x, y], [x + bw, y + bh]]], dtype=torch.float32)
    pts = pts / torch.tensor([w, h], dtype=torch.float32) * model.image_size
    return {"point_coords": pts, "point_labels": torch.tensor([[2, 3]], dtype=torch.int32)}


def first_frame(model, img, box, w, h, out, prefix):
    backbone_out = model.forward_image(img)
    _, vision_feats, vision_pos, feat_sizes = model._prepare_backbone_features(backbone_out)
    hw = feat_sizes[-1]
    seeded.compact(out, f"{prefix}vision_features", backbone_out["vision_features"])
    seeded.compact(out, f"{prefix}vision_pos_enc", backbone_out["vision_pos_enc"][-1])
    high_res = [x.permute(1, 2, 0).view(x.size(1), x.size(2), *s) for x, s in zip(vision_feats[:-1], feat_sizes[:-1])]
    seeded.compact(out, f"{prefix}high_res_s0", high_res[0])
    seeded.compact(out, f"{prefix}high_res_s1", high_res[1])
    pix = vision_feats[-1] + model.no_mem_embed
    pix = pix.permute(1, 2, 0).view(1, model.hidden_dim, *hw)
    seeded.compact(out, f"{prefix}pix_feat", pix)
    pts = box_points(model, box, w, h)
    seeded.whole(out, f"{prefix}point_coords", pts["point_coords"])
    sparse, dense = model.sam_prompt_encoder(points=(pts["point_coords"], pts["point_labels"]), boxes=None, masks=None)
    dec = model.sam_mask_decoder
    masks, iou, tokens, obj = dec.predict_masks(
        image_embeddings=pix, image_pe=model.sam_prompt_encoder.get_dense_pe(),
        sparse_prompt_embeddings=sparse, dense_prompt_embeddings=dense,
        repeat_image=False, high_res_features=high_res)
    seeded.compact(out, f"{prefix}all_masks", masks)
    seeded.whole(out, f"{prefix}all_iou", iou)
    seeded.compact(out, f"{prefix}all_tokens", tokens)
    seeded.whole(out, f"{prefix}obj", obj)
    # what the video predictor does on the prompted frame: 2 points -> single-mask output
    multimask = model._use_multimask(True, pts)
    res = model._forward_sam_heads(pix, point_inputs=pts, high_res_features=high_res, multimask_output=multimask)
    low_res_chosen = res[3]
    seeded.compact(out, f"{prefix}chosen_low_res", low_res_chosen)
    seeded.whole(out, f"{prefix}multimask", torch.tensor([int(multimask)], dtype=torch.int64))
    for mm in (True, False):
        r = model._forward_sam_heads(pix, point_inputs=pts, high_res_features=high_res, multimask_output=mm)
        tag = "multi" if mm else "single"
        seeded.whole(out, f"{prefix}{tag}_iou", r[2])
        seeded.compact(out, f"{prefix}{tag}_low_res", r[3])
    # frame-size mask as the video predictor returns it (fill_hole_area off)
    up = F.interpolate(low_res_chosen, size=(h, w), mode="bilinear", align_corners=False)[0, 0] > 0
    ys, xs = torch.nonzero(up, as_tuple=True)
    if len(xs):
        bbox = [xs.min().item(), ys.min().item(), xs.max().item() + 1 - xs.min().item(), ys.max().item() + 1 - ys.min().item()]
    else:
        bbox = [0, 0, 0, 0]
    seeded.whole(out, f"{prefix}frame_mask_box", torch.tensor(bbox, dtype=torch.float32))
    seeded.whole(out, f"{prefix}frame_mask_area", torch.tensor([int(up.sum())], dtype=torch.int64))
    print(prefix, "iou", iou.numpy(), "obj", obj.numpy(), "multimask", multimask, "box", bbox, "area", int(up.sum()))


def tiny():
    from sam2.build_sam import build_sam2

    model = build_sam2("configs/sam2.1/sam2.1_hiera_t.yaml", ckpt_path=None, device="cpu", mode="eval")
    seeded.fill_seeded(model, SEED)
    img = seeded.parity_input(seeded.crossing_frame_u8(), 1024)
    out = {}
    first_frame(model, img, GT_BOX, 360, 240, out, "")
    seeded.save(out, os.path.join(FIX, "sam2_tiny_frame0.safetensors"))


MICRO = {
    "_target_": "sam2.modeling.sam2_base.SAM2Base",
    "image_encoder": {
        "_target_": "sam2.modeling.backbones.image_encoder.ImageEncoder",
        "scalp": 1,
        "trunk": {"_target_": "sam2.modeling.backbones.hieradet.Hiera", "embed_dim": 4, "num_heads": 1,
                  "stages": [1, 1, 2, 1], "global_att_blocks": [3], "window_pos_embed_bkg_spatial_size": [4, 4],
                  "window_spec": [4, 4, 4, 2]},
        "neck": {"_target_": "sam2.modeling.backbones.image_encoder.FpnNeck",
                 "position_encoding": {"_target_": "sam2.modeling.position_encoding.PositionEmbeddingSine",
                                       "num_pos_feats": 16, "normalize": True, "scale": None, "temperature": 10000},
                 "d_model": 16, "backbone_channel_list": [32, 16, 8, 4], "fpn_top_down_levels": [2, 3],
                 "fpn_interp_model": "nearest"},
    },
    "memory_attention": {
        "_target_": "sam2.modeling.memory_attention.MemoryAttention", "d_model": 16, "pos_enc_at_input": True,
        "num_layers": 1,
        "layer": {"_target_": "sam2.modeling.memory_attention.MemoryAttentionLayer", "activation": "relu",
                  "dim_feedforward": 32, "dropout": 0.1, "pos_enc_at_attn": False, "d_model": 16,
                  "pos_enc_at_cross_attn_keys": True, "pos_enc_at_cross_attn_queries": False,
                  "self_attention": {"_target_": "sam2.modeling.sam.transformer.RoPEAttention", "rope_theta": 10000.0,
                                     "feat_sizes": [16, 16], "embedding_dim": 16, "num_heads": 1,
                                     "downsample_rate": 1, "dropout": 0.1},
                  "cross_attention": {"_target_": "sam2.modeling.sam.transformer.RoPEAttention", "rope_theta": 10000.0,
                                      "feat_sizes": [16, 16], "rope_k_repeat": True, "embedding_dim": 16,
                                      "num_heads": 1, "downsample_rate": 1, "dropout": 0.1, "kv_in_dim": 8}},
    },
    "memory_encoder": {
        "_target_": "sam2.modeling.memory_encoder.MemoryEncoder", "out_dim": 8, "in_dim": 16,
        "position_encoding": {"_target_": "sam2.modeling.position_encoding.PositionEmbeddingSine",
                              "num_pos_feats": 8, "normalize": True, "scale": None, "temperature": 10000},
        # stride 4 (two conv steps to the total stride 16, the official has four of stride 2)
        # keeps the 1 -> 16 -> 256 channel ladder instead of 1 -> 4 -> 16 -> 64 -> 256: the
        # 256 x 64 x 3 x 3 step alone was a quarter of the file
        "mask_downsampler": {"_target_": "sam2.modeling.memory_encoder.MaskDownSampler", "embed_dim": 16,
                             "kernel_size": 3, "stride": 4, "padding": 1},
        "fuser": {"_target_": "sam2.modeling.memory_encoder.Fuser", "num_layers": 1,
                  "layer": {"_target_": "sam2.modeling.memory_encoder.CXBlock", "dim": 16, "kernel_size": 7,
                            "padding": 3, "layer_scale_init_value": 1e-6, "use_dwconv": True}},
    },
    "num_maskmem": 7, "image_size": 256, "sigmoid_scale_for_mem_enc": 20.0, "sigmoid_bias_for_mem_enc": -10.0,
    "use_mask_input_as_output_without_sam": True, "directly_add_no_mem_embed": True, "no_obj_embed_spatial": True,
    "use_high_res_features_in_sam": True, "multimask_output_in_sam": True, "iou_prediction_use_sigmoid": True,
    "use_obj_ptrs_in_encoder": True, "add_tpos_enc_to_obj_ptrs": True, "proj_tpos_enc_in_obj_ptrs": True,
    "use_signed_tpos_enc_to_obj_ptrs": True, "only_obj_ptrs_in_the_past_for_eval": True, "pred_obj_scores": True,
    "pred_obj_scores_mlp": True, "fixed_no_obj_ptr": True, "multimask_output_for_tracking": True,
    "use_multimask_token_for_obj_ptr": True, "multimask_min_pt_num": 0, "multimask_max_pt_num": 1,
    "use_mlp_for_obj_ptr_proj": True, "compile_image_encoder": False,
    "sam_mask_decoder_extra_args": {"dynamic_multimask_via_stability": True,
                                    "dynamic_multimask_stability_delta": 0.05,
                                    "dynamic_multimask_stability_thresh": 0.98},
}


def micro():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    model = instantiate(OmegaConf.create(MICRO), _recursive_=True).eval()
    seeded.fill_seeded(model, SEED)
    torch.save({"model": model.state_dict()}, os.path.join(FIX, "sam2_micro.pt"))
    img = seeded.parity_input(seeded.crossing_frame_u8(), 256)
    out = {}
    first_frame(model, img, GT_BOX, 360, 240, out, "")
    seeded.save(out, os.path.join(FIX, "sam2_micro_expected.safetensors"))
    n = sum(p.numel() for p in model.state_dict().values())
    print("micro parameters", n, "pt bytes", os.path.getsize(os.path.join(FIX, "sam2_micro.pt")))


if __name__ == "__main__":
    micro()
    tiny()
