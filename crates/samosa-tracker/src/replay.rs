//! A method's policies on a scripted candidate stream ([`crate::stream`]) in
//! place of the model: the same mask policy, memory policy and memory bank as
//! [`crate::Tracker`], fed the stream's candidates, masks and feature maps, so
//! that the decisions can be compared with the published code's on the same
//! stream (`tools/published_replay.py`) or studied without recomputing SAM.

use crate::bank::{FrameRecord, MemoryBank};
use crate::config::{BoxConvention, MethodConfig, OutputConfig};
use crate::methods;
use crate::policy::{CandidateView, MaskChoice, MaskPolicy, MemoryPolicy, Sam21};
use crate::stream::{pixel_box_to_bbox, rle_decode, StreamError, StreamFrame, StreamHeader};
use crate::tracker::{candidate_geometry, output_box, CandidateGeometry, FrameResult};
use candle_core::{DType, Device, Tensor};
use sam2::{fill_holes, resize_bilinear, FrameOutput, NO_OBJ_SCORE};
use samosa_geometry::{mask_to_box, BBox};
use serde::{Deserialize, Serialize};

/// What can go wrong replaying a stream.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The stream is malformed.
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The motion predictor's weights cannot be used.
    #[error("motion predictor: {0}")]
    MotionWeights(#[from] samosa_mp::WeightsError),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A method whose decisions a candidate stream cannot replay.
    #[error(
        "method {0} cannot be replayed: its candidates depend on the memories it \
         admits, which a recorded stream does not follow (run it on frames instead)"
    )]
    MemoryDependent(&'static str),
    /// Frames out of order.
    #[error("frame {got} given where frame {expected} was expected")]
    Order {
        /// The frame given.
        got: usize,
        /// The next frame.
        expected: usize,
    },
}

/// What a method decided on one frame: the keys `samosa replay --decisions`
/// and `tools/published_replay.py` write.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// The frame's index.
    pub frame: usize,
    /// The candidate kept.
    pub chosen: usize,
    /// The motion predictor's (SAMURAI: the Kalman filter's) box for this frame,
    /// `[x, y, w, h]` in the model's 1024² space, when it had one.
    pub mp_box: Option<[f64; 4]>,
    /// EDRM flagged an error on this frame.
    pub edrm_error: bool,
    /// EDRM recovered on this frame (overrode the choice with a candidate that
    /// matches the prototype).
    pub edrm_recovered: bool,
    /// The frames whose memories the frame attended to, ascending (the prompted
    /// frame included; none for the prompted frame itself).
    pub memories: Vec<usize>,
    /// The object counts as present.
    pub present: bool,
    /// The output box `[x, y, w, h]` in frame pixels, in the configured
    /// convention; `0,0,0,0` when absent or empty.
    #[serde(rename = "box")]
    pub output_box: [f64; 4],
}

impl Decision {
    fn new(
        frame: usize,
        choice: &MaskChoice,
        mut memories: Vec<usize>,
        present: bool,
        out: Option<BBox>,
    ) -> Self {
        memories.sort_unstable();
        memories.dedup();
        Self {
            frame,
            chosen: choice.index,
            mp_box: choice.predicted_box.map(|b| b.xywh()),
            edrm_error: choice.error_flagged,
            edrm_recovered: choice.recovered,
            memories,
            present,
            output_box: out.map_or([0.0; 4], |b| b.xywh()),
        }
    }

    /// The decision of a tracked frame ([`crate::Tracker`] with the same keys).
    pub fn from_result(r: &FrameResult) -> Self {
        Self::new(
            r.frame_idx,
            &r.choice,
            r.memories.clone(),
            r.present,
            r.output_box,
        )
    }
}

/// A method's policies on a stream: [`Replay::frame`] once per stream frame,
/// frame 0 (the prompted frame) first.
pub struct Replay {
    header: StreamHeader,
    mask_policy: Box<dyn MaskPolicy>,
    memory_policy: Box<dyn MemoryPolicy>,
    bank: MemoryBank,
    min_obj_score_logits: f32,
    candidate_boxes: BoxConvention,
    output: OutputConfig,
    fill_hole_area: usize,
    prompt_box: Option<BBox>,
    next: usize,
    placeholder: Tensor,
}

impl Replay {
    /// The policies of `method` on the stream described by `header` (SAM 2.1's
    /// memory sizes: 7 memories, 16 object pointers; `num_frames`: the stream's
    /// length, which limits the pointers as the reference does). The prompted
    /// frame's output box (with `output.first_frame_box = "prompt"`) is the
    /// header's `source.prompt_box` when given, else the mask's.
    pub fn new(
        method: &MethodConfig,
        header: &StreamHeader,
        num_frames: Option<usize>,
    ) -> Result<Self, ReplayError> {
        header.validate()?;
        if method.method == crate::Method::Dam4Sam {
            return Err(ReplayError::MemoryDependent(method.method.name()));
        }
        let sam21 = Sam21::new(7, 16, num_frames);
        let mask_policy = methods::mask_policy(method, false)?;
        let memory_policy = methods::memory_policy(method, sam21);
        let bank =
            MemoryBank::with_archive(memory_policy.history_len(), memory_policy.archive_len());
        let prompt_box = header
            .source
            .as_ref()
            .and_then(|s| s.get("prompt_box"))
            .and_then(|b| serde_json::from_value::<[f64; 4]>(b.clone()).ok())
            .map(|[x, y, w, h]| BBox::new(x, y, w, h));
        Ok(Self {
            header: header.clone(),
            mask_policy,
            memory_policy,
            bank,
            min_obj_score_logits: method.min_obj_score_logits as f32,
            candidate_boxes: method.candidates.box_convention,
            output: method.output.clone(),
            fill_hole_area: 8,
            prompt_box,
            next: 0,
            placeholder: Tensor::zeros(1, DType::F32, &Device::Cpu)?,
        })
    }

    /// The stream's header.
    pub fn header(&self) -> &StreamHeader {
        &self.header
    }

    /// The method's decisions on the next frame of the stream.
    pub fn frame(&mut self, f: &StreamFrame) -> Result<Decision, ReplayError> {
        if f.frame != self.next {
            return Err(ReplayError::Order {
                got: f.frame,
                expected: self.next,
            });
        }
        f.validate()?;
        let h = &self.header;
        let present = f.obj > self.min_obj_score_logits;
        let (ms, fs, c) = (h.mask_size, h.feature_size, h.feature_dim);
        let m = f.iou.len();
        // the decoder's masks, emptied by the method's presence gate
        let mut bits = Vec::with_capacity(m);
        for shape in &f.masks {
            bits.push(match (shape, present) {
                (Some(s), true) => h.mask_bits(f.frame, s)?,
                _ => vec![false; ms * ms],
            });
        }
        let [inside, outside] = h.logits;
        let mut logits = Vec::with_capacity(m * ms * ms);
        for b in &bits {
            logits.extend(b.iter().map(|&on| match (present, on) {
                (false, _) => NO_OBJ_SCORE,
                (true, true) => inside,
                (true, false) => outside,
            }));
        }
        let low_res = Tensor::from_vec(logits.clone(), (1, m, ms, ms), &Device::Cpu)?;
        let feature = Tensor::from_vec(
            h.feature_values(f.frame, &f.feat)?,
            (1, c, fs, fs),
            &Device::Cpu,
        )?;
        let geometry = self.geometry(f, &low_res, present)?;
        let view = CandidateView {
            frame_idx: f.frame,
            multimask: f.multimask,
            iou: &f.iou,
            boxes: &geometry.boxes,
            object_score_logit: f.obj,
            masks: Some(&low_res),
            conditioned_feature: Some(&feature),
            hires_masks: geometry.hires.as_deref(),
        };
        let (choice, memories) = if f.frame == 0 {
            self.bank.clear();
            self.mask_policy.reset();
            let chosen = if f.multimask {
                crate::policy::argmax(&f.iou)
            } else {
                0
            };
            self.mask_policy.on_prompt(&view, chosen)?;
            let pixels = count_set(&bits[chosen]);
            self.bank
                .add_conditioning(self.record(0, &f.iou, chosen, f.obj, None, pixels));
            (MaskChoice::index(chosen), Vec::new())
        } else {
            let sel = self.memory_policy.select(f.frame, &self.bank);
            let memories: Vec<usize> = sel
                .memories
                .iter()
                .filter(|(fr, _)| self.bank.get(*fr).is_some())
                .map(|&(fr, _)| fr)
                .collect();
            let mut choice = self.mask_policy.choose(&view, &self.bank)?;
            choice.index = choice.index.min(m - 1);
            let pixels = count_set(&bits[choice.index]);
            let record = self.record(
                f.frame,
                &f.iou,
                choice.index,
                f.obj,
                choice.motion_score,
                pixels,
            );
            let policy = &self.memory_policy;
            self.bank.push_keeping(record, |r| policy.keep(r));
            (choice, memories)
        };
        let mask_box = if present {
            self.frame_box(
                f,
                choice.index,
                &logits[choice.index * ms * ms..][..ms * ms],
            )
        } else {
            None
        };
        self.next += 1;
        let out = output_box(&self.output, f.frame == 0, mask_box, self.prompt_box);
        Ok(Decision::new(f.frame, &choice, memories, present, out))
    }

    fn record(
        &self,
        frame_idx: usize,
        iou: &[f32],
        chosen: usize,
        obj: f32,
        motion_score: Option<f32>,
        mask_pixels: usize,
    ) -> FrameRecord {
        let p = &self.placeholder;
        FrameRecord {
            frame_idx,
            output: FrameOutput {
                low_res: p.clone(),
                obj_ptr: p.clone(),
                memory_features: p.clone(),
                memory_pos_enc: p.clone(),
                object_score_logit: obj,
                iou: iou[chosen],
            },
            motion_score,
            mask_pixels,
        }
    }

    /// Boxes and model-space masks: recorded ones when the stream has them,
    /// else from the masks' logits upsampled as the tracker does.
    fn geometry(
        &self,
        f: &StreamFrame,
        low_res: &Tensor,
        present: bool,
    ) -> Result<CandidateGeometry, ReplayError> {
        let size = self.header.model_size;
        let want_hires = self.mask_policy.reads_hires_masks();
        let mut g = match &f.boxes {
            Some(boxes) => {
                let edge: Vec<Option<BBox>> = boxes
                    .iter()
                    .map(|b| b.filter(|_| present).map(|b| pixel_box_to_bbox(&b)))
                    .collect();
                CandidateGeometry {
                    boxes: edge
                        .iter()
                        .map(|b| b.and_then(|b| self.candidate_boxes.convert(b)))
                        .collect(),
                    edge_boxes: edge,
                    hires: None,
                }
            }
            None => candidate_geometry(low_res, size, self.candidate_boxes, want_hires)?,
        };
        if want_hires {
            if let Some(hires) = &f.hires {
                let mut masks = Vec::with_capacity(hires.len());
                for r in hires {
                    let bits = rle_decode(r, size * size).ok_or_else(|| StreamError::Invalid {
                        frame: f.frame,
                        msg: format!("hires run lengths do not add up to {}", size * size),
                    })?;
                    masks.push(if present {
                        bits
                    } else {
                        vec![false; size * size]
                    });
                }
                g.hires = Some(masks);
            } else if g.hires.is_none() {
                g = candidate_geometry(low_res, size, self.candidate_boxes, true)?;
            }
        }
        Ok(g)
    }

    /// The chosen mask's pixel-edge box at frame size: recorded, or its logits
    /// hole-filled and upsampled as the tracker's output mask.
    fn frame_box(&self, f: &StreamFrame, chosen: usize, chosen_logits: &[f32]) -> Option<BBox> {
        if let Some(boxes) = &f.frame_boxes {
            return boxes
                .get(chosen)
                .copied()
                .flatten()
                .map(|b| pixel_box_to_bbox(&b));
        }
        let ms = self.header.mask_size;
        let [w, h] = self.header.image_size.map(|v| v as usize);
        let mut v = chosen_logits.to_vec();
        if self.fill_hole_area > 0 {
            fill_holes(&mut v, ms, ms, self.fill_hole_area);
        }
        let up = resize_bilinear(&v, ms, ms, w, h);
        let mask: Vec<bool> = up.iter().map(|&x| x > 0.0).collect();
        mask_to_box(&mask, w, h)
    }
}

/// Pixels set in a stream mask.
fn count_set(bits: &[bool]) -> usize {
    bits.iter().filter(|&&b| b).count()
}
