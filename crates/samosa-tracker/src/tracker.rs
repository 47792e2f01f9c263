//! The tracking loop: one frame in, one result out.

use crate::bank::{FrameRecord, MemoryBank};
use crate::config::{BoxConvention, FirstFrameBox, MethodConfig, OutputConfig};
use crate::methods;
use crate::policy::{CandidateView, MaskChoice, MaskPolicy, MemoryPolicy, Sam21};
use crate::stream::{bbox_to_pixel_box, rle_encode, FeatureMap, MaskShape, StreamFrame};
use candle_core::{Device, Tensor};
use image::RgbImage;
use sam2::preprocess_frame;
use sam2::{fill_holes, logits_to_frame_mask, resize_bilinear, FrameMask};
use sam2::{FramePrompt, PointLabel, PromptPoint, Sam2Error, Sam2VideoModel};
use samosa_geometry::{mask_to_box, BBox};
use std::time::Instant;

/// What can go wrong tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// The model failed.
    #[error(transparent)]
    Model(#[from] Sam2Error),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// `step` before `init`.
    #[error("step() called before init()")]
    NotInitialized,
    /// The motion predictor's weights cannot be used.
    #[error("motion predictor: {0}")]
    MotionWeights(#[from] samosa_mp::WeightsError),
    /// A frame of another size than the first.
    #[error("frame {frame} is {width}x{height}, the first frame was {first_width}x{first_height}")]
    FrameSize {
        /// The frame's index.
        frame: usize,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The first frame's width.
        first_width: u32,
        /// The first frame's height.
        first_height: u32,
    },
}

/// `Result` with [`TrackerError`].
pub type Result<T> = std::result::Result<T, TrackerError>;

/// How the tracker runs the model (the method's own settings are in [`MethodConfig`](crate::MethodConfig)).
#[derive(Debug, Clone)]
pub struct TrackerConfig {
    /// Fill background holes of at most this many low-res pixels in the output masks
    /// (8 in the reference video predictor; 0 turns it off, as parity runs need).
    pub fill_hole_area: usize,
    /// The video length when known: the reference normalizes the object pointers'
    /// temporal encoding by it.
    /// `None` for live streams (treated as long).
    pub num_frames: Option<usize>,
    /// The object counts as present above this object-score logit (SAM 2.1: 0;
    /// [`Tracker::from_config`] takes it from the method configuration).
    pub min_obj_score_logits: f32,
    /// How candidate masks are boxed for the policies ([`Tracker::from_config`]:
    /// the method's `candidates.box_convention`).
    pub candidate_boxes: BoxConvention,
    /// How [`FrameResult::output_box`] is given (the method's `output`).
    pub output: OutputConfig,
    /// Add a positive click at a box prompt's centre (the method's
    /// `prompt.center_click`).
    pub center_click: bool,
    /// Fill [`FrameResult::stream`] with what the policies read (for
    /// `samosa track --record-stream`).
    pub record_stream: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            fill_hole_area: 8,
            num_frames: None,
            min_obj_score_logits: 0.0,
            candidate_boxes: BoxConvention::PixelEdges,
            output: OutputConfig::default(),
            center_click: false,
            record_stream: false,
        }
    }
}

/// What one frame gave.
#[derive(Debug, Clone)]
pub struct FrameResult {
    /// 0-based index of the frame since `init`.
    pub frame_idx: usize,
    /// The object's box in frame pixels; `None` when judged absent or the mask is empty.
    pub bbox: Option<BBox>,
    /// The mask at frame size.
    pub mask: FrameMask,
    /// Predicted IoU of each candidate and which one was kept.
    pub candidate_iou: Vec<f32>,
    /// Index of the kept candidate.
    pub chosen: usize,
    /// Object-score logit of the frame.
    pub object_score_logit: f32,
    /// The object is judged present (object score logit > `min_obj_score_logits`).
    pub present: bool,
    /// What the mask policy decided and why (boxes in the 1024² model space).
    pub choice: MaskChoice,
    /// The motion predictor's box for this frame in frame pixels, when it had one.
    pub predicted_box: Option<BBox>,
    /// The frames whose memories this frame attended to (the prompted one
    /// included), in attention order; empty for the prompted frame.
    pub memories: Vec<usize>,
    /// The box a result file gets for this frame, in the configured convention
    /// ([`TrackerConfig::output`]): the given box or the mask's on the prompted
    /// frame; `None` (written `0,0,0,0`) when absent or empty.
    pub output_box: Option<BBox>,
    /// What the policies read on this frame, as a stream line (with
    /// [`TrackerConfig::record_stream`]).
    pub stream: Option<StreamFrame>,
    /// Where the frame's time went (tracked frames; zeros for the prompted one).
    pub times: StepTimes,
}

/// Seconds spent in each part of a track step (wall clock; on CUDA/Metal the
/// device is synchronized at the end of each part, so that each part's time is
/// its own work's).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTimes {
    /// Resizing and normalizing the frame.
    pub preprocess: f64,
    /// Hiera and the FPN neck.
    pub image_encoder: f64,
    /// Memory selection, memory attention, prompt encoder and mask decoder.
    pub memory_attention_and_decoder: f64,
    /// Candidate boxes and the mask policy (SAMURAI's filter, SAMOSA's MP and EDRM).
    pub policy: f64,
    /// Object pointer and the new memory (memory encoder).
    pub memory_encoder: f64,
    /// Hole filling and the frame-size mask.
    pub postprocess: f64,
}

impl StepTimes {
    /// The whole step.
    pub fn total(&self) -> f64 {
        self.preprocess
            + self.image_encoder
            + self.memory_attention_and_decoder
            + self.policy
            + self.memory_encoder
            + self.postprocess
    }
}

/// A streaming SAM 2.1 tracker for one object: [`Tracker::init`] on the prompted frame, then [`Tracker::step`] per frame. The model is borrowed; the policies decide.
pub struct Tracker<'m> {
    model: &'m Sam2VideoModel,
    config: TrackerConfig,
    mask_policy: Box<dyn MaskPolicy + 'm>,
    memory_policy: Box<dyn MemoryPolicy + 'm>,
    bank: MemoryBank,
    next_frame: usize,
    frame_size: Option<(u32, u32)>,
    prompt_box: Option<BBox>,
    device: Device,
}

/// Boxes of each candidate's low-res mask `[1, M, 256, 256]` upsampled (bilinear) to
/// the `image_size`² model space, as SAMURAI and SAMOSA box their high-res masks
/// (pixel edges).
pub fn candidate_boxes(low_res: &Tensor, image_size: usize) -> Result<Vec<Option<BBox>>> {
    let (_, m, h, w) = low_res.dims4()?;
    let v = low_res.flatten_all()?.to_vec1::<f32>()?;
    Ok((0..m)
        .map(|i| hires_mask(&v[i * h * w..(i + 1) * h * w], w, h, image_size))
        .map(|(b, _)| b)
        .collect())
}

/// The pixel-edge box and the binarized `size²` mask of one low-res logit map.
fn hires_mask(low: &[f32], w: usize, h: usize, size: usize) -> (Option<BBox>, Vec<bool>) {
    if low.iter().all(|&x| x <= 0.0) {
        return (None, Vec::new());
    }
    let high = resize_bilinear(low, w, h, size, size);
    let mask: Vec<bool> = high.iter().map(|&x| x > 0.0).collect();
    (mask_to_box(&mask, size, size), mask)
}

/// What the policies read of the candidates' masks besides the masks: their
/// boxes in the model space and, when asked, their binarized model-space masks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CandidateGeometry {
    /// Each candidate's box in the configured convention (`None`: empty).
    pub boxes: Vec<Option<BBox>>,
    /// Each candidate's pixel-edge box (`None`: empty), for recordings.
    pub edge_boxes: Vec<Option<BBox>>,
    /// Each candidate's binarized `image_size²` mask (empty vector: empty mask).
    pub hires: Option<Vec<Vec<bool>>>,
}

/// [`CandidateGeometry`] of low-res logits `[1, M, h, w]`, upsampled to
/// `image_size²` as the published code does.
pub fn candidate_geometry(
    low_res: &Tensor,
    image_size: usize,
    convention: BoxConvention,
    want_hires: bool,
) -> candle_core::Result<CandidateGeometry> {
    let (_, m, h, w) = low_res.dims4()?;
    let v = low_res.flatten_all()?.to_vec1::<f32>()?;
    let mut g = CandidateGeometry::default();
    let mut hires = Vec::new();
    for i in 0..m {
        let (b, mask) = hires_mask(&v[i * h * w..(i + 1) * h * w], w, h, image_size);
        g.edge_boxes.push(b);
        g.boxes.push(b.and_then(|b| convention.convert(b)));
        if want_hires {
            hires.push(if mask.is_empty() {
                vec![false; image_size * image_size]
            } else {
                mask
            });
        }
    }
    g.hires = want_hires.then_some(hires);
    Ok(g)
}

fn view<'a>(
    frame_idx: usize,
    cand: &'a sam2::FrameCandidates,
    geometry: &'a CandidateGeometry,
) -> CandidateView<'a> {
    CandidateView {
        frame_idx,
        multimask: cand.multimask,
        iou: &cand.iou,
        boxes: &geometry.boxes,
        object_score_logit: cand.object_score_logit,
        masks: Some(&cand.low_res),
        conditioned_feature: Some(&cand.conditioned_feature),
        hires_masks: geometry.hires.as_deref(),
    }
}

/// A box prompt with the published scripts' centre click, `(⌊x + w/2⌋, ⌊y + h/2⌋)`,
/// added (a prompt with clicks, or without a box, is left alone).
pub fn with_center_click(prompt: &FramePrompt) -> FramePrompt {
    match prompt.bbox {
        Some(b) if prompt.points.is_empty() => FramePrompt {
            bbox: Some(b),
            points: vec![PromptPoint {
                x: (b.x + b.w / 2.0).floor(),
                y: (b.y + b.h / 2.0).floor(),
                label: PointLabel::Positive,
            }],
        },
        _ => prompt.clone(),
    }
}

/// The box a result file gets: on the prompted frame the given box or the
/// mask's, as configured; in the configured convention.
pub fn output_box(
    output: &OutputConfig,
    frame_idx: usize,
    mask_box: Option<BBox>,
    prompt_box: Option<BBox>,
) -> Option<BBox> {
    if frame_idx == 0 && output.first_frame_box == FirstFrameBox::Prompt {
        if let Some(p) = prompt_box {
            return Some(p);
        }
    }
    mask_box.and_then(|b| output.box_convention.convert(b))
}

impl<'m> Tracker<'m> {
    /// A tracker running `model` with the given policies (see [`Tracker::from_config`] for the methods' own).
    pub fn new(
        model: &'m Sam2VideoModel,
        config: TrackerConfig,
        mask_policy: Box<dyn MaskPolicy + 'm>,
        memory_policy: Box<dyn MemoryPolicy + 'm>,
    ) -> Self {
        let bank =
            MemoryBank::with_archive(memory_policy.history_len(), memory_policy.archive_len());
        let device = model.image.no_mem_embed.device().clone();
        Self {
            model,
            config,
            mask_policy,
            memory_policy,
            bank,
            next_frame: 0,
            frame_size: None,
            prompt_box: None,
            device,
        }
    }

    /// The `sam2.1` method.
    pub fn sam21(model: &'m Sam2VideoModel, config: TrackerConfig) -> Self {
        Self::from_config(
            model,
            config,
            &MethodConfig::for_method(crate::Method::Sam21),
        )
        .expect("sam2.1 loads no weights")
    }

    /// The tracker of a method configuration (`sam2.1`, `samurai`, `samosa` and
    /// its presets and switches; see [`MethodConfig`]).
    pub fn from_config(
        model: &'m Sam2VideoModel,
        config: TrackerConfig,
        method: &MethodConfig,
    ) -> Result<Self> {
        let m = &model.config().memory;
        let sam21 = Sam21::new(m.num_maskmem, m.max_obj_ptrs_in_encoder, config.num_frames);
        let config = TrackerConfig {
            min_obj_score_logits: method.min_obj_score_logits as f32,
            candidate_boxes: method.candidates.box_convention,
            output: method.output.clone(),
            center_click: method.prompt.center_click,
            ..config
        };
        let large = model.config().variant == Some(sam2::Variant::Large);
        let mask = methods::mask_policy(method, large)?;
        let memory = methods::memory_policy(method, sam21);
        Ok(Self::new(model, config, mask, memory))
    }

    /// Records what the policies read on each frame into
    /// [`FrameResult::stream`] (see [`TrackerConfig::record_stream`]).
    pub fn set_record_stream(&mut self, on: bool) {
        self.config.record_stream = on;
    }

    /// The memories stored so far.
    pub fn bank(&self) -> &MemoryBank {
        &self.bank
    }

    /// Starts (or restarts) tracking: `frame` is frame 0, prompted with `prompt` in
    /// its pixels. All state of a previous video is dropped.
    pub fn init(&mut self, frame: &RgbImage, prompt: &FramePrompt) -> Result<FrameResult> {
        let (w, h) = frame.dimensions();
        prompt.validate(w, h)?;
        let prompt = if self.config.center_click {
            with_center_click(prompt)
        } else {
            prompt.clone()
        };
        self.bank.clear();
        self.mask_policy.reset();
        self.frame_size = Some((w, h));
        self.prompt_box = prompt.bbox;
        let size = self.model.config().image_size;
        let feats = self
            .model
            .image
            .encode_image(&preprocess_frame(frame, size, &self.device)?)?;
        let prompts = prompt.to_model_prompts(w, h, size, &self.device)?;
        let cand = self.model.candidates_gated(
            &feats,
            Some((&prompts, prompt.num_points())),
            &[],
            &[],
            self.config.num_frames,
            self.config.min_obj_score_logits,
        )?;
        let chosen = if cand.multimask { cand.argmax_iou() } else { 0 };
        let geometry = self.geometry(&cand)?;
        // the reference encodes the prompted frame's memory from its output mask,
        // which has had its holes filled
        let chosen_low = cand.low_res.narrow(1, chosen, 1)?.squeeze(1)?.squeeze(0)?;
        let filled = self.filled(&chosen_low)?;
        let output = self
            .model
            .commit(&feats, &cand, chosen, true, Some(&filled))?;
        let record = self.record(0, output, None)?;
        self.mask_policy
            .on_prompt(&view(0, &cand, &geometry), chosen)?;
        let mut result = self.result(
            0,
            &filled,
            0,
            &cand.iou,
            MaskChoice::index(chosen),
            cand.object_score_logit,
        )?;
        if self.config.record_stream {
            result.stream = Some(self.stream_frame(0, &cand, &geometry)?);
        }
        self.bank.prompted = Some(record);
        self.next_frame = 1;
        Ok(result)
    }

    /// Tracks the object into the next frame.
    pub fn step(&mut self, frame: &RgbImage) -> Result<FrameResult> {
        let (first_w, first_h) = self.frame_size.ok_or(TrackerError::NotInitialized)?;
        let (w, h) = frame.dimensions();
        let idx = self.next_frame;
        if (w, h) != (first_w, first_h) {
            return Err(TrackerError::FrameSize {
                frame: idx,
                width: w,
                height: h,
                first_width: first_w,
                first_height: first_h,
            });
        }
        let size = self.model.config().image_size;
        let mut times = StepTimes::default();
        let mut clock = Instant::now();
        let device = self.device.clone();
        let mut lap = |slot: &mut f64| -> Result<()> {
            // queued GPU work is counted in the part that queued it
            device.synchronize()?;
            *slot = clock.elapsed().as_secs_f64();
            clock = Instant::now();
            Ok(())
        };
        let input = preprocess_frame(frame, size, &self.device)?;
        lap(&mut times.preprocess)?;
        let feats = self.model.image.encode_image(&input)?;
        lap(&mut times.image_encoder)?;
        let sel = self.memory_policy.select(idx, &self.bank);
        let mut memories = Vec::with_capacity(sel.memories.len());
        for &(f, t_pos) in &sel.memories {
            if let Some(r) = self.bank.get(f) {
                memories.push(r.output.spatial_memory(t_pos)?);
            }
        }
        let pointers: Vec<_> = sel
            .pointers
            .iter()
            .filter_map(|&f| {
                self.bank
                    .get(f)
                    .map(|r| r.output.pointer(idx as i64 - f as i64))
            })
            .collect();
        let cand = self.model.candidates_gated(
            &feats,
            None,
            &memories,
            &pointers,
            self.config.num_frames,
            self.config.min_obj_score_logits,
        )?;
        lap(&mut times.memory_attention_and_decoder)?;
        let geometry = self.geometry(&cand)?;
        let mut choice = self
            .mask_policy
            .choose(&view(idx, &cand, &geometry), &self.bank)?;
        choice.index = choice.index.min(cand.iou.len() - 1);
        let stream = if self.config.record_stream {
            Some(self.stream_frame(idx, &cand, &geometry)?)
        } else {
            None
        };
        lap(&mut times.policy)?;
        let output = self
            .model
            .commit(&feats, &cand, choice.index, false, None)?;
        lap(&mut times.memory_encoder)?;
        let low = output.low_res.clone();
        let record = self.record(idx, output, choice.motion_score)?;
        let policy = &self.memory_policy;
        self.bank.push_keeping(record, |r| policy.keep(r));
        self.next_frame += 1;
        // hole filling and the frame-size mask on the host, from one download of
        // the chosen mask
        let fill = self.config.fill_hole_area;
        let mut result =
            self.result(idx, &low, fill, &cand.iou, choice, cand.object_score_logit)?;
        lap(&mut times.postprocess)?;
        result.times = times;
        result.memories = sel.memories.iter().map(|&(f, _)| f).collect();
        result.stream = stream;
        Ok(result)
    }

    fn filled(&self, low_res: &Tensor) -> Result<Tensor> {
        if self.config.fill_hole_area == 0 {
            return Ok(low_res.clone());
        }
        let (h, w) = low_res.dims2()?;
        let mut v = low_res.flatten_all()?.to_vec1::<f32>()?;
        fill_holes(&mut v, w, h, self.config.fill_hole_area);
        Ok(Tensor::from_vec(v, (h, w), low_res.device())?)
    }

    fn record(
        &self,
        frame_idx: usize,
        output: sam2::FrameOutput,
        motion_score: Option<f32>,
    ) -> Result<FrameRecord> {
        Ok(FrameRecord {
            frame_idx,
            output,
            motion_score,
        })
    }

    /// The candidates' boxes (and model-space masks) when the mask policy reads
    /// them or the stream is recorded.
    fn geometry(&self, cand: &sam2::FrameCandidates) -> Result<CandidateGeometry> {
        let record = self.config.record_stream;
        if self.mask_policy.reads_boxes() || record {
            Ok(candidate_geometry(
                &cand.low_res,
                self.model.config().image_size,
                self.config.candidate_boxes,
                self.mask_policy.reads_hires_masks(),
            )?)
        } else {
            Ok(CandidateGeometry::default())
        }
    }

    /// The stream line of a frame: binary masks, the feature cells they cover,
    /// and the exact boxes (model space and frame size) a replay cannot rebuild
    /// from binary masks.
    fn stream_frame(
        &self,
        frame: usize,
        cand: &sam2::FrameCandidates,
        geometry: &CandidateGeometry,
    ) -> Result<StreamFrame> {
        let (_, m, mh, mw) = cand.low_res.dims4()?;
        let logits = cand.low_res.flatten_all()?.to_vec1::<f32>()?;
        let (w, h) = self.frame_size.expect("set by init");
        let (_, c, fh, fw) = cand.conditioned_feature.dims4()?;
        let feat = cand
            .conditioned_feature
            .to_dtype(candle_core::DType::F32)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let mut masks = Vec::with_capacity(m);
        let mut frame_boxes = Vec::with_capacity(m);
        let mut covered = vec![false; fh * fw];
        for k in 0..m {
            let low = &logits[k * mh * mw..(k + 1) * mh * mw];
            let bits: Vec<bool> = low.iter().map(|&v| v > 0.0).collect();
            if !bits.iter().any(|&b| b) {
                masks.push(None);
                frame_boxes.push(None);
                continue;
            }
            for (p, _) in bits.iter().enumerate().filter(|(_, b)| **b) {
                // the feature cell whose block holds the pixel (integer scale);
                // every cell otherwise
                let (y, x) = (p / mw, p % mw);
                if mh % fh == 0 && mw % fw == 0 {
                    covered[(y / (mh / fh)) * fw + x / (mw / fw)] = true;
                } else {
                    covered.iter_mut().for_each(|c| *c = true);
                }
            }
            masks.push(Some(MaskShape::Rle {
                rle: rle_encode(&bits),
            }));
            let t = Tensor::from_slice(low, (mh, mw), &candle_core::Device::Cpu)?;
            let filled = self.filled(&t)?;
            let fm = logits_to_frame_mask(&filled, w as usize, h as usize, 0)?;
            frame_boxes.push(fm.bbox().map(|b| bbox_to_pixel_box(&b)));
        }
        let cells = covered
            .iter()
            .enumerate()
            .filter(|(_, c)| **c)
            .map(|(cell, _)| (cell, (0..c).map(|ch| feat[ch * fh * fw + cell]).collect()))
            .collect();
        Ok(StreamFrame {
            frame,
            multimask: cand.multimask,
            iou: cand.iou.clone(),
            obj: cand.object_score_logit,
            masks,
            feat: FeatureMap::Cells {
                bg_vec: vec![0.0; c],
                cells,
            },
            boxes: Some(
                geometry
                    .edge_boxes
                    .iter()
                    .map(|b| b.map(|b| bbox_to_pixel_box(&b)))
                    .collect(),
            ),
            frame_boxes: Some(frame_boxes),
            hires: geometry
                .hires
                .as_ref()
                .map(|h| h.iter().map(|m| rle_encode(m)).collect()),
        })
    }

    fn result(
        &self,
        frame_idx: usize,
        low_res: &Tensor,
        fill_hole_area: usize,
        iou: &[f32],
        choice: MaskChoice,
        obj: f32,
    ) -> Result<FrameResult> {
        let (w, h) = self.frame_size.expect("set by init");
        let mask = logits_to_frame_mask(low_res, w as usize, h as usize, fill_hole_area)?;
        let present = obj > self.config.min_obj_score_logits;
        let bbox = if present { mask.bbox() } else { None };
        let size = self.model.config().image_size as f64;
        let output_box = output_box(&self.config.output, frame_idx, bbox, self.prompt_box);
        Ok(FrameResult {
            frame_idx,
            bbox,
            mask,
            candidate_iou: iou.to_vec(),
            chosen: choice.index,
            object_score_logit: obj,
            present,
            predicted_box: choice
                .predicted_box
                .map(|b| b.scale(w as f64 / size, h as f64 / size)),
            choice,
            memories: Vec::new(),
            output_box,
            stream: None,
            times: StepTimes::default(),
        })
    }
}
