//! The tracking loop: one frame in, one result out.

pub use crate::error::{Result, TrackerError};
use crate::geometry::view;
pub use crate::geometry::{
    candidate_boxes, candidate_geometry, output_box, with_center_click, CandidateGeometry,
};
pub use crate::results::{FrameResult, StepTimes};

use crate::bank::{FrameRecord, MemoryBank};
use crate::config::{BoxConvention, MethodConfig, OutputConfig};
use crate::methods;
use crate::policy::{Admission, FrameOutcome, MaskChoice, MaskPolicy, MemoryPolicy, Sam21};
use crate::stream::{bbox_to_pixel_box, rle_encode, FeatureMap, MaskShape, StreamFrame};
use candle_core::{Device, Tensor};
use image::RgbImage;
use sam2::preprocess_frame_with;
use sam2::{fill_holes, logits_to_frame_mask, FrameMask};
use sam2::{FramePrompt, FrameQuery, Sam2VideoModel};
use samosa_geometry::BBox;
use std::collections::BTreeMap;
use std::time::Instant;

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
    /// Prompt with the SAM heads' mask for a box instead of the box (the
    /// method's `prompt.mask_from_box`).
    pub mask_from_box: bool,
    /// How frames are resized to the model's input (the method's `frame_resize`).
    pub frame_resize: sam2::FrameResize,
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
            mask_from_box: false,
            frame_resize: sam2::FrameResize::PilBicubic,
            record_stream: false,
        }
    }
}

/// Identifies an object of a run (the reference's `obj_id`; a one-object run uses 1).
pub type ObjectId = u32;

/// The policies of one object: which mask it keeps, which memories it attends to.
pub type ObjectPolicies<'m> = (Box<dyn MaskPolicy + 'm>, Box<dyn MemoryPolicy + 'm>);

type PolicyFactory<'m> = Box<dyn FnMut() -> Result<ObjectPolicies<'m>> + Send + 'm>;

/// The model a tracker runs: borrowed (`&model`, the tracker lives no longer than
/// it) or shared (`Arc<Sam2VideoModel>`: a `Tracker<'static>` that can move to
/// another thread, several of them over one model).
pub enum ModelRef<'m> {
    /// A borrowed model.
    Borrowed(&'m Sam2VideoModel),
    /// A model shared by reference count.
    Shared(std::sync::Arc<Sam2VideoModel>),
}

impl std::ops::Deref for ModelRef<'_> {
    type Target = Sam2VideoModel;
    fn deref(&self) -> &Sam2VideoModel {
        match self {
            ModelRef::Borrowed(m) => m,
            ModelRef::Shared(m) => m,
        }
    }
}

impl<'m> From<&'m Sam2VideoModel> for ModelRef<'m> {
    fn from(m: &'m Sam2VideoModel) -> Self {
        ModelRef::Borrowed(m)
    }
}

impl From<std::sync::Arc<Sam2VideoModel>> for ModelRef<'_> {
    fn from(m: std::sync::Arc<Sam2VideoModel>) -> Self {
        ModelRef::Shared(m)
    }
}

impl<'m> From<&'m std::sync::Arc<Sam2VideoModel>> for ModelRef<'_> {
    fn from(m: &'m std::sync::Arc<Sam2VideoModel>) -> Self {
        ModelRef::Shared(m.clone())
    }
}

/// One object's own state: its policies (MP history, EDRM prototype, SAMURAI's
/// filter live there), its memories and pointers.
struct ObjectTrack<'m> {
    id: ObjectId,
    mask_policy: Box<dyn MaskPolicy + 'm>,
    memory_policy: Box<dyn MemoryPolicy + 'm>,
    bank: MemoryBank,
    /// The frame of the object's first prompt and that prompt's box.
    first_prompt: (usize, Option<BBox>),
    /// Results of conditioning frames computed ahead ([`Tracker::add_prompt_on`]),
    /// handed out when their frame is stepped.
    ahead: BTreeMap<usize, FrameResult>,
    /// For conditioning frames computed ahead of an object already tracked
    /// ([`Tracker::condition_ahead`]): what the mask policy restarts from when
    /// the run reaches the frame (its candidates, their geometry, the chosen one).
    deferred: BTreeMap<usize, (sam2::FrameCandidates, CandidateGeometry, usize)>,
}

/// A streaming SAM 2.1 tracker of one or several objects: [`Tracker::init`] (or
/// [`Tracker::init_objects`]) on the first frame, then [`Tracker::step`] (or
/// [`Tracker::step_all`]) per frame. Objects are added, corrected or removed on any
/// frame ([`Tracker::add_prompt`], [`Tracker::remove_object`]); each object has its
/// own memories and method state, the image encoder runs once per frame for all.
/// The model is borrowed or shared ([`ModelRef`]: `&model` or an
/// `Arc<Sam2VideoModel>`); the policies decide. A tracker is `Send`: it can run on
/// another thread than the one that made it.
pub struct Tracker<'m> {
    model: ModelRef<'m>,
    config: TrackerConfig,
    factory: PolicyFactory<'m>,
    /// Policies of removed objects, reset, for the next new object.
    spare: Vec<ObjectPolicies<'m>>,
    objects: Vec<ObjectTrack<'m>>,
    pending: BTreeMap<usize, Vec<(ObjectId, FramePrompt)>>,
    next_frame: usize,
    frame_size: Option<(u32, u32)>,
    device: Device,
    empty_bank: MemoryBank,
}

/// A frame from a raw buffer of `width × height` RGB pixels (3 bytes each, row by
/// row, no padding), checked for its length; the pixels are copied.
pub fn rgb_frame(rgb: &[u8], width: u32, height: u32) -> Result<RgbImage> {
    let expected = width as u64 * height as u64 * 3;
    if width == 0 || height == 0 || rgb.len() as u64 != expected {
        return Err(TrackerError::RawFrame {
            width,
            height,
            expected,
            found: rgb.len(),
        });
    }
    Ok(RgbImage::from_raw(width, height, rgb.to_vec()).expect("the length is checked"))
}

/// What one frame's processing shares across its objects.
struct FrameCtx<'a> {
    model: &'a Sam2VideoModel,
    config: &'a TrackerConfig,
    size: (u32, u32),
    device: &'a Device,
}

impl<'m> Tracker<'m> {
    /// A tracker of one object running `model` with the given policies (see
    /// [`Tracker::from_config`] for the methods' own, and [`Tracker::with_policies`]
    /// to track several objects with your own).
    pub fn new(
        model: impl Into<ModelRef<'m>>,
        config: TrackerConfig,
        mask_policy: Box<dyn MaskPolicy + 'm>,
        memory_policy: Box<dyn MemoryPolicy + 'm>,
    ) -> Self {
        let mut once = Some((mask_policy, memory_policy));
        Self::with_policies(model, config, move || {
            once.take().ok_or(TrackerError::OnePolicySet)
        })
    }

    /// A tracker whose every object gets the policies `policies` makes (called
    /// once per object; the policies of a removed object are reused).
    pub fn with_policies(
        model: impl Into<ModelRef<'m>>,
        config: TrackerConfig,
        policies: impl FnMut() -> Result<ObjectPolicies<'m>> + Send + 'm,
    ) -> Self {
        let model = model.into();
        let device = model.image.no_mem_embed.device().clone();
        Self {
            model,
            config,
            factory: Box::new(policies),
            spare: Vec::new(),
            objects: Vec::new(),
            pending: BTreeMap::new(),
            next_frame: 0,
            frame_size: None,
            device,
            empty_bank: MemoryBank::default(),
        }
    }

    /// The `sam2.1` method.
    pub fn sam21(model: impl Into<ModelRef<'m>>, config: TrackerConfig) -> Self {
        Self::from_config(
            model,
            config,
            &MethodConfig::for_method(crate::Method::Sam21),
        )
        .expect("sam2.1 loads no weights")
    }

    /// The tracker of a method configuration (`sam2.1`, `samurai`, `samosa` and
    /// its presets and switches; see [`MethodConfig`]); every object runs the
    /// method with its own state.
    pub fn from_config(
        model: impl Into<ModelRef<'m>>,
        config: TrackerConfig,
        method: &MethodConfig,
    ) -> Result<Self> {
        let model = model.into();
        let m = &model.config().memory.base;
        let sam21 = Sam21::new(m.num_maskmem, m.max_obj_ptrs_in_encoder, config.num_frames);
        let config = TrackerConfig {
            min_obj_score_logits: method.min_obj_score_logits as f32,
            candidate_boxes: method.candidates.box_convention,
            output: method.output.clone(),
            center_click: method.prompt.center_click,
            mask_from_box: method.prompt.mask_from_box,
            frame_resize: method.frame_resize,
            ..config
        };
        let large = model.config().variant == Some(sam2::Variant::Large);
        let method = method.clone();
        let make = move || -> Result<ObjectPolicies<'m>> {
            Ok((
                methods::mask_policy(&method, large)?,
                methods::memory_policy(&method, sam21.clone()),
            ))
        };
        // the method's weights are read now, so that a bad file fails here
        let mut first = Some(make()?);
        Ok(Self::with_policies(model, config, move || {
            match first.take() {
                Some(p) => Ok(p),
                None => make(),
            }
        }))
    }

    /// Records what the policies read on each frame into
    /// [`FrameResult::stream`] (see [`TrackerConfig::record_stream`]).
    pub fn set_record_stream(&mut self, on: bool) {
        self.config.record_stream = on;
    }

    /// The memories of the first object (an empty bank before `init`).
    pub fn bank(&self) -> &MemoryBank {
        self.objects.first().map_or(&self.empty_bank, |o| &o.bank)
    }

    /// The memories of object `id`.
    pub fn bank_of(&self, id: ObjectId) -> Option<&MemoryBank> {
        self.objects.iter().find(|o| o.id == id).map(|o| &o.bank)
    }

    /// The objects tracked, in the order they were added.
    pub fn objects(&self) -> Vec<ObjectId> {
        self.objects.iter().map(|o| o.id).collect()
    }

    /// The index the next [`Tracker::step`] gives its frame.
    pub fn next_frame(&self) -> usize {
        self.next_frame
    }

    /// Starts (or restarts) tracking one object (id 1): `frame` is frame 0,
    /// prompted with `prompt` in its pixels. All state of a previous video is dropped.
    pub fn init(&mut self, frame: &RgbImage, prompt: &FramePrompt) -> Result<FrameResult> {
        let mut results = self.init_objects(frame, &[(1, prompt.clone())])?;
        Ok(results.remove(0))
    }

    /// [`Tracker::init`] on a raw frame ([`rgb_frame`]: `width × height` pixels,
    /// R, G, B bytes, row by row), e.g. a camera's or a decoder's buffer.
    pub fn init_rgb(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
        prompt: &FramePrompt,
    ) -> Result<FrameResult> {
        self.init(&rgb_frame(rgb, width, height)?, prompt)
    }

    /// [`Tracker::step`] on a raw frame (see [`Tracker::init_rgb`]).
    pub fn step_rgb(&mut self, rgb: &[u8], width: u32, height: u32) -> Result<FrameResult> {
        self.step(&rgb_frame(rgb, width, height)?)
    }

    /// Starts (or restarts) tracking: `frame` is frame 0 and each `(id, prompt)`
    /// starts an object on it. All state of a previous video is dropped. One
    /// result per object, in the given order.
    pub fn init_objects(
        &mut self,
        frame: &RgbImage,
        objects: &[(ObjectId, FramePrompt)],
    ) -> Result<Vec<FrameResult>> {
        if objects.is_empty() {
            return Err(TrackerError::NoObjects);
        }
        let (w, h) = frame.dimensions();
        for (k, (id, prompt)) in objects.iter().enumerate() {
            if objects[..k].iter().any(|(other, _)| other == id) {
                return Err(TrackerError::DuplicateObject(*id));
            }
            prompt.validate(w, h)?;
        }
        self.start_video(w, h);
        let feats = self.encode(frame)?;
        let mut results = Vec::with_capacity(objects.len());
        for (id, prompt) in objects {
            results.push(self.start_object(*id, 0, &feats, prompt)?);
        }
        self.next_frame = 1;
        Ok(results)
    }

    /// Starts a new video of `width × height` frames with no object yet: all
    /// state of a previous video is dropped; objects then come with
    /// [`Tracker::add_prompt_on`] or [`Tracker::add_prompt`] before the first
    /// [`Tracker::step_all`] (frame 0).
    pub fn start_video(&mut self, width: u32, height: u32) {
        for o in std::mem::take(&mut self.objects) {
            self.recycle(o);
        }
        self.pending.clear();
        self.frame_size = Some((width, height));
        self.next_frame = 0;
    }

    /// Gives object `object` a prompt on frame `frame_index` (the next frame or a
    /// later one; frames count from `init`'s 0), applied when [`Tracker::step_all`]
    /// reaches it: a new object starts there (SAM 2.1's conditioning frame, no
    /// memory); a tracked one is corrected there (the frame is tracked, then
    /// decoded again with the prompt and its tracked mask logits, as the reference
    /// corrects a tracked frame, and kept as a conditioning frame; the method's
    /// state restarts from the corrected mask).
    pub fn add_prompt(
        &mut self,
        frame_index: usize,
        object: ObjectId,
        prompt: FramePrompt,
    ) -> Result<()> {
        let (w, h) = self.future_frame_size(frame_index)?;
        prompt.validate(w, h)?;
        self.check_not_prompted(frame_index, object)?;
        self.pending
            .entry(frame_index)
            .or_default()
            .push((object, prompt));
        Ok(())
    }

    /// Starts object `object` on the future frame `frame_index` (its pixels
    /// `frame`) now, so that every frame tracked before it already attends to it,
    /// as the reference's conditioning frames do when prompts are given before
    /// propagating (offline runs). The object must not be tracked yet on that
    /// frame; for an object that is new, it is tracked on the frames before too.
    pub fn add_prompt_on(
        &mut self,
        frame_index: usize,
        frame: &RgbImage,
        object: ObjectId,
        prompt: &FramePrompt,
    ) -> Result<FrameResult> {
        let (w, h) = self.future_frame_size(frame_index)?;
        self.check_size(frame_index, frame, (w, h))?;
        prompt.validate(w, h)?;
        self.check_not_prompted(frame_index, object)?;
        let feats = self.encode(frame)?;
        let result = self.start_object(object, frame_index, &feats, prompt)?;
        let o = self
            .objects
            .iter_mut()
            .find(|o| o.id == object)
            .expect("started");
        o.ahead.insert(frame_index, result.clone());
        Ok(result)
    }

    /// A later prompt of object `object`, already tracked, on the future frame
    /// `frame_index` (its pixels `frame`), given before the run reaches it: as the
    /// reference treats a prompt added before propagating on a frame the object has
    /// not been tracked on (`is_init_cond_frame`), the frame is computed now from
    /// the prompt alone, without memories, and stored as a conditioning frame that
    /// every frame tracked before it attends to; when the run reaches it, that is
    /// its result and the method restarts from it. (A prompt applied when the run
    /// reaches its frame, to the tracked mask, is [`Tracker::add_prompt`].)
    pub fn condition_ahead(
        &mut self,
        frame_index: usize,
        frame: &RgbImage,
        object: ObjectId,
        prompt: &FramePrompt,
    ) -> Result<FrameResult> {
        let (w, h) = self.future_frame_size(frame_index)?;
        if !self.objects.iter().any(|o| o.id == object) {
            return Err(TrackerError::UnknownObject(object));
        }
        self.check_size(frame_index, frame, (w, h))?;
        prompt.validate(w, h)?;
        self.check_not_prompted(frame_index, object)?;
        let feats = self.encode(frame)?;
        let prompt = if self.config.center_click {
            with_center_click(prompt)
        } else {
            prompt.clone()
        };
        let ctx = FrameCtx {
            model: &self.model,
            config: &self.config,
            size: (w, h),
            device: &self.device,
        };
        let o = self
            .objects
            .iter_mut()
            .find(|o| o.id == object)
            .expect("checked");
        let (cand, chosen) = o.prompt_candidates(&ctx, &feats, &prompt)?;
        let geometry = ctx.geometry(&cand, o.mask_policy.as_ref())?;
        let result = o.store_conditioning(&ctx, frame_index, &feats, &cand, &geometry, chosen)?;
        o.ahead.insert(frame_index, result.clone());
        o.deferred.insert(frame_index, (cand, geometry, chosen));
        Ok(result)
    }

    /// Stops tracking object `id` and drops its memories; the other objects are
    /// not affected.
    pub fn remove_object(&mut self, id: ObjectId) -> Result<()> {
        let k = self
            .objects
            .iter()
            .position(|o| o.id == id)
            .ok_or(TrackerError::UnknownObject(id))?;
        let o = self.objects.remove(k);
        self.recycle(o);
        for prompts in self.pending.values_mut() {
            prompts.retain(|(obj, _)| *obj != id);
        }
        Ok(())
    }

    /// Tracks the one object into the next frame (see [`Tracker::step_all`] for
    /// several).
    pub fn step(&mut self, frame: &RgbImage) -> Result<FrameResult> {
        let starting = self.pending.get(&self.next_frame).map_or(0, |v| {
            v.iter()
                .filter(|(id, _)| !self.objects.iter().any(|o| o.id == *id))
                .count()
        });
        let n = self.objects.len() + starting;
        if n > 1 {
            return Err(TrackerError::SeveralObjects(n));
        }
        let mut results = self.step_all(frame)?;
        results.pop().ok_or(TrackerError::NotInitialized)
    }

    /// Tracks every object into the next frame, applying the prompts given for
    /// it: one result per object (the objects in the order they were added, new
    /// ones last). The image encoder runs once; its time is in every result.
    pub fn step_all(&mut self, frame: &RgbImage) -> Result<Vec<FrameResult>> {
        let first = self.frame_size.ok_or(TrackerError::NotInitialized)?;
        let idx = self.next_frame;
        self.check_size(idx, frame, first)?;
        let size = self.model.config().image_size;
        let mut shared = StepTimes::default();
        let clock = Instant::now();
        let input = preprocess_frame_with(frame, size, self.config.frame_resize, &self.device)?;
        self.device.synchronize()?;
        shared.preprocess = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let feats = self.model.image.encode_image(&input)?;
        self.device.synchronize()?;
        shared.image_encoder = clock.elapsed().as_secs_f64();
        let prompts = self.pending.remove(&idx).unwrap_or_default();
        let ctx = FrameCtx {
            model: &self.model,
            config: &self.config,
            size: first,
            device: &self.device,
        };
        let mut results = Vec::with_capacity(self.objects.len() + prompts.len());
        for o in &mut self.objects {
            if let Some(r) = o.ahead.remove(&idx) {
                if let Some((cand, geometry, chosen)) = o.deferred.remove(&idx) {
                    // the method restarts from the prompted frame now that the run is there
                    o.mask_policy
                        .on_prompt(&view(idx, &cand, &geometry), chosen)?;
                }
                results.push(r);
                continue;
            }
            let correction = prompts.iter().find(|(id, _)| *id == o.id).map(|(_, p)| p);
            let mut r = o.track(&ctx, idx, &feats, correction)?;
            r.times.preprocess = shared.preprocess;
            r.times.image_encoder = shared.image_encoder;
            results.push(r);
        }
        for (id, prompt) in &prompts {
            if !self.objects.iter().any(|o| o.id == *id) {
                let mut r = self.start_object(*id, idx, &feats, prompt)?;
                r.times.preprocess = shared.preprocess;
                r.times.image_encoder = shared.image_encoder;
                results.push(r);
            }
        }
        self.next_frame += 1;
        Ok(results)
    }

    /// The video's frame size, for a prompt on `frame_index`, which must
    /// not be a frame already tracked.
    fn future_frame_size(&self, frame_index: usize) -> Result<(u32, u32)> {
        let size = self.frame_size.ok_or(TrackerError::NotInitialized)?;
        if frame_index < self.next_frame {
            return Err(TrackerError::PastFrame {
                frame: frame_index,
                next: self.next_frame,
            });
        }
        Ok(size)
    }

    /// Refuses a second prompt of `object` on `frame_index` (queued for the
    /// run, or conditioning ahead).
    fn check_not_prompted(&self, frame_index: usize, object: ObjectId) -> Result<()> {
        let queued = self
            .pending
            .get(&frame_index)
            .is_some_and(|v| v.iter().any(|(id, _)| *id == object));
        let ahead = self
            .objects
            .iter()
            .any(|o| o.id == object && o.ahead.contains_key(&frame_index));
        if queued || ahead {
            return Err(TrackerError::PromptedTwice {
                object,
                frame: frame_index,
            });
        }
        Ok(())
    }

    fn check_size(&self, idx: usize, frame: &RgbImage, first: (u32, u32)) -> Result<()> {
        let (w, h) = frame.dimensions();
        if (w, h) != first {
            return Err(TrackerError::FrameSize {
                frame: idx,
                width: w,
                height: h,
                first_width: first.0,
                first_height: first.1,
            });
        }
        Ok(())
    }

    fn encode(&self, frame: &RgbImage) -> Result<sam2::ImageFeatures> {
        let size = self.model.config().image_size;
        Ok(self.model.image.encode_image(&preprocess_frame_with(
            frame,
            size,
            self.config.frame_resize,
            &self.device,
        )?)?)
    }

    fn recycle(&mut self, o: ObjectTrack<'m>) {
        let (mut mask, mut memory) = (o.mask_policy, o.memory_policy);
        mask.reset();
        memory.reset();
        self.spare.push((mask, memory));
    }

    /// Object `id`'s conditioning frame `idx` from `prompt` alone (no memory): a
    /// new object, or a tracked one on a frame it has not been tracked on yet.
    fn start_object(
        &mut self,
        id: ObjectId,
        idx: usize,
        feats: &sam2::ImageFeatures,
        prompt: &FramePrompt,
    ) -> Result<FrameResult> {
        let prompt = if self.config.center_click {
            with_center_click(prompt)
        } else {
            prompt.clone()
        };
        if !self.objects.iter().any(|o| o.id == id) {
            let (mask_policy, memory_policy) = match self.spare.pop() {
                Some(p) => p,
                None => (self.factory)()?,
            };
            let bank =
                MemoryBank::with_archive(memory_policy.history_len(), memory_policy.archive_len());
            self.objects.push(ObjectTrack {
                id,
                mask_policy,
                memory_policy,
                bank,
                first_prompt: (idx, prompt.bbox),
                ahead: BTreeMap::new(),
                deferred: BTreeMap::new(),
            });
        }
        let ctx = FrameCtx {
            model: &self.model,
            config: &self.config,
            size: self.frame_size.expect("set by init"),
            device: &self.device,
        };
        let o = self.objects.iter_mut().find(|o| o.id == id).expect("added");
        o.start(&ctx, idx, feats, &prompt)
    }
}

impl ObjectTrack<'_> {
    /// A prompt's candidates from the prompt alone (`is_init_cond_frame`: no
    /// memories) and the one kept: the best predicted IoU when several.
    fn prompt_candidates(
        &self,
        ctx: &FrameCtx,
        feats: &sam2::ImageFeatures,
        prompt: &FramePrompt,
    ) -> Result<(sam2::FrameCandidates, usize)> {
        let size = ctx.model.config().image_size;
        if let Some(mask) = prompt.mask_input(size, ctx.device)? {
            let cand = ctx
                .model
                .mask_candidates(feats, &mask, ctx.config.min_obj_score_logits)?;
            return Ok((cand, 0));
        }
        let (w, h) = ctx.size;
        let prompts = prompt.to_model_prompts(w, h, size, ctx.device)?;
        if ctx.config.mask_from_box && prompt.points.is_empty() && prompt.bbox.is_some() {
            // the SAM heads' single mask for the box, whatever the object score
            // says, at frame size: the frame's prompt is that mask
            let query = FrameQuery::prompted(&prompts, prompt.num_points())
                .with_num_frames(ctx.config.num_frames)
                .with_min_obj_score_logits(f32::NEG_INFINITY);
            let from_box = ctx.model.frame_candidates(feats, &query)?;
            let low = from_box.low_res.narrow(1, 0, 1)?.squeeze(1)?.squeeze(0)?;
            let mask = logits_to_frame_mask(&low, w as usize, h as usize, 0)?;
            let mask = FramePrompt::from_mask(mask)
                .mask_input(size, ctx.device)?
                .expect("a mask prompt");
            let cand = ctx
                .model
                .mask_candidates(feats, &mask, ctx.config.min_obj_score_logits)?;
            return Ok((cand, 0));
        }
        let query = FrameQuery::prompted(&prompts, prompt.num_points())
            .with_num_frames(ctx.config.num_frames)
            .with_min_obj_score_logits(ctx.config.min_obj_score_logits);
        let cand = ctx.model.frame_candidates(feats, &query)?;
        let chosen = if cand.multimask { cand.argmax_iou() } else { 0 };
        Ok((cand, chosen))
    }

    /// A conditioning frame from the prompt alone (`is_init_cond_frame`).
    fn start(
        &mut self,
        ctx: &FrameCtx,
        idx: usize,
        feats: &sam2::ImageFeatures,
        prompt: &FramePrompt,
    ) -> Result<FrameResult> {
        let (cand, chosen) = self.prompt_candidates(ctx, feats, prompt)?;
        self.keep_prompted(ctx, idx, feats, &cand, chosen, Vec::new())
    }

    /// Stores a prompted frame's chosen candidate as a conditioning frame and
    /// restarts the method's state from it.
    fn keep_prompted(
        &mut self,
        ctx: &FrameCtx,
        idx: usize,
        feats: &sam2::ImageFeatures,
        cand: &sam2::FrameCandidates,
        chosen: usize,
        memories: Vec<usize>,
    ) -> Result<FrameResult> {
        let geometry = ctx.geometry(cand, self.mask_policy.as_ref())?;
        let mut result = self.store_conditioning(ctx, idx, feats, cand, &geometry, chosen)?;
        self.mask_policy
            .on_prompt(&view(idx, cand, &geometry), chosen)?;
        result.memories = memories;
        Ok(result)
    }

    /// Stores a prompted frame's chosen candidate as a conditioning frame (the
    /// method's state untouched) and returns the frame's result.
    fn store_conditioning(
        &mut self,
        ctx: &FrameCtx,
        idx: usize,
        feats: &sam2::ImageFeatures,
        cand: &sam2::FrameCandidates,
        geometry: &CandidateGeometry,
        chosen: usize,
    ) -> Result<FrameResult> {
        // the reference encodes a prompted frame's memory from its output mask,
        // which has had its holes filled
        let chosen_low = cand.low_res.narrow(1, chosen, 1)?.squeeze(1)?.squeeze(0)?;
        let filled = ctx.filled(&chosen_low)?;
        let output = ctx.model.commit(feats, cand, chosen, true, Some(&filled))?;
        self.bank.add_conditioning(FrameRecord {
            frame_idx: idx,
            output,
            motion_score: None,
            mask_pixels: positive_pixels(&filled)?,
        });
        let mut result = ctx.result(
            self,
            idx,
            &filled,
            &cand.iou,
            MaskChoice::index(chosen),
            cand.object_score_logit,
        )?;
        if ctx.config.record_stream {
            result.stream = Some(ctx.stream_frame(idx, cand, geometry)?);
        }
        Ok(result)
    }

    /// Tracks the object into frame `idx`, then applies `correction` if given.
    fn track(
        &mut self,
        ctx: &FrameCtx,
        idx: usize,
        feats: &sam2::ImageFeatures,
        correction: Option<&FramePrompt>,
    ) -> Result<FrameResult> {
        let mut times = StepTimes::default();
        let mut clock = Instant::now();
        let device = ctx.device.clone();
        let mut lap = |slot: &mut f64| -> Result<()> {
            // queued GPU work is counted in the part that queued it
            device.synchronize()?;
            *slot = clock.elapsed().as_secs_f64();
            clock = Instant::now();
            Ok(())
        };
        if let Some(prompt) = correction.filter(|p| p.mask.is_some()) {
            // a mask is the frame's output whatever the memories say
            return self.start(ctx, idx, feats, prompt);
        }
        // select memories, decode, choose
        let attended = self.select_memories(idx)?;
        let query = FrameQuery::tracked(&attended.memories, &attended.pointers)
            .with_num_frames(attended.num_frames.or(ctx.config.num_frames))
            .with_min_obj_score_logits(ctx.config.min_obj_score_logits);
        let cand = ctx.model.frame_candidates(feats, &query)?;
        lap(&mut times.memory_attention_and_decoder)?;
        let geometry = ctx.geometry(&cand, self.mask_policy.as_ref())?;
        let mut choice = self
            .mask_policy
            .choose(&view(idx, &cand, &geometry), &self.bank)?;
        choice.index = choice.index.min(cand.iou.len() - 1);
        if let Some(prompt) = correction {
            let mut r = self.correct(ctx, idx, feats, &cand, choice.index, prompt, attended)?;
            lap(&mut times.memory_encoder)?;
            r.times = times;
            return Ok(r);
        }
        let stream = if ctx.config.record_stream {
            Some(ctx.stream_frame(idx, &cand, &geometry)?)
        } else {
            None
        };
        // where the frame's memory goes
        let chosen = cand
            .low_res
            .narrow(1, choice.index, 1)?
            .squeeze(1)?
            .squeeze(0)?;
        let filled = ctx.filled(&chosen)?;
        let mask = ctx.frame_mask(&filled)?;
        let admission = self.memory_policy.admit(&FrameOutcome {
            frame_idx: idx,
            multimask: cand.multimask,
            iou: &cand.iou,
            chosen: choice.index,
            low_res: &cand.low_res,
            mask: &mask,
        })?;
        lap(&mut times.policy)?;
        // commit: the chosen mask's memory into the bank (encoded as a prompted
        // frame's, from the binarized output mask, where it is kept as one)
        let as_conditioning = admission == Admission::Conditioning;
        let output = ctx.model.commit(
            feats,
            &cand,
            choice.index,
            as_conditioning,
            as_conditioning.then_some(&filled),
        )?;
        lap(&mut times.memory_encoder)?;
        let record = FrameRecord {
            frame_idx: idx,
            output,
            motion_score: choice.motion_score,
            mask_pixels: positive_pixels(&filled)?,
        };
        if as_conditioning {
            self.bank.add_conditioning(record);
        } else {
            let policy = &self.memory_policy;
            self.bank.push_keeping(record, |r| policy.keep(r));
        }
        self.memory_policy.maintain(&mut self.bank);
        let mut result = ctx.result_with_mask(
            self,
            idx,
            mask,
            &filled,
            &cand.iou,
            choice,
            cand.object_score_logit,
        )?;
        lap(&mut times.postprocess)?;
        result.times = times;
        result.memories = attended.frames;
        result.stream = stream;
        Ok(result)
    }

    /// The memories and object pointers frame `idx` attends to, as the memory
    /// policy selects them from the bank.
    fn select_memories(&self, idx: usize) -> Result<Attended> {
        let sel = self.memory_policy.select(idx, &self.bank);
        let mut memories = Vec::with_capacity(sel.memories.len());
        for &(f, t_pos) in &sel.memories {
            if let Some(r) = self.bank.get(f) {
                memories.push(r.output.spatial_memory(t_pos)?);
            }
        }
        let pointers = sel
            .pointers
            .iter()
            .filter_map(|&f| {
                self.bank
                    .get(f)
                    .map(|r| r.output.pointer(idx as i64 - f as i64))
            })
            .collect();
        Ok(Attended {
            memories,
            pointers,
            frames: sel.memories.iter().map(|&(f, _)| f).collect(),
            num_frames: sel.num_frames,
        })
    }

    /// `add_new_points_or_box` on a tracked frame: the clicks and the tracked
    /// candidate's mask logits (clamped to ±32) through the SAM heads,
    /// memory-conditioned; the frame becomes a prompted one.
    #[allow(clippy::too_many_arguments)]
    fn correct(
        &mut self,
        ctx: &FrameCtx,
        idx: usize,
        feats: &sam2::ImageFeatures,
        cand: &sam2::FrameCandidates,
        tracked: usize,
        prompt: &FramePrompt,
        attended: Attended,
    ) -> Result<FrameResult> {
        let tracked = cand.low_res.narrow(1, tracked, 1)?.squeeze(1)?.squeeze(0)?;
        let prev = ctx.filled(&tracked)?.clamp(-32f32, 32f32)?;
        let (w, h) = ctx.size;
        let size = ctx.model.config().image_size;
        let prompt = if ctx.config.center_click {
            with_center_click(prompt)
        } else {
            prompt.clone()
        };
        let mut prompts = prompt.to_model_prompts(w, h, size, ctx.device)?;
        prompts.masks = Some(prev.unsqueeze(0)?.unsqueeze(0)?);
        let query = FrameQuery::corrected(
            &prompts,
            prompt.num_points(),
            &attended.memories,
            &attended.pointers,
        )
        .with_num_frames(attended.num_frames.or(ctx.config.num_frames))
        .with_min_obj_score_logits(ctx.config.min_obj_score_logits);
        let corrected = ctx.model.frame_candidates(feats, &query)?;
        let chosen = if corrected.multimask {
            corrected.argmax_iou()
        } else {
            0
        };
        self.keep_prompted(ctx, idx, feats, &corrected, chosen, attended.frames)
    }
}

/// What a tracked frame attends to: the selected memories and object
/// pointers, and the frames the memories come from.
struct Attended {
    memories: Vec<sam2::SpatialMemory>,
    pointers: Vec<sam2::ObjectPointer>,
    frames: Vec<usize>,
    /// The video length the pointers' encoding is normalized by, where the
    /// memory policy fixes it.
    num_frames: Option<usize>,
}

/// Pixels set (logit > 0) in a low-res mask.
fn positive_pixels(low_res: &Tensor) -> Result<usize> {
    Ok(low_res
        .flatten_all()?
        .to_vec1::<f32>()?
        .iter()
        .filter(|&&v| v > 0.0)
        .count())
}

impl FrameCtx<'_> {
    fn filled(&self, low_res: &Tensor) -> Result<Tensor> {
        if self.config.fill_hole_area == 0 {
            return Ok(low_res.clone());
        }
        let (h, w) = low_res.dims2()?;
        let mut v = low_res.flatten_all()?.to_vec1::<f32>()?;
        fill_holes(&mut v, w, h, self.config.fill_hole_area);
        Ok(Tensor::from_vec(v, (h, w), low_res.device())?)
    }

    /// The candidates' boxes (and model-space masks) when the mask policy reads
    /// them or the stream is recorded.
    fn geometry(
        &self,
        cand: &sam2::FrameCandidates,
        policy: &dyn MaskPolicy,
    ) -> Result<CandidateGeometry> {
        if policy.reads_boxes() || self.config.record_stream {
            Ok(candidate_geometry(
                &cand.low_res,
                self.model.config().image_size,
                self.config.candidate_boxes,
                policy.reads_hires_masks(),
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
        let (w, h) = self.size;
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

    /// The frame-size mask of (hole-filled) low-res logits.
    fn frame_mask(&self, low_res: &Tensor) -> Result<FrameMask> {
        let (w, h) = self.size;
        Ok(logits_to_frame_mask(low_res, w as usize, h as usize, 0)?)
    }

    fn result(
        &self,
        object: &ObjectTrack,
        frame_idx: usize,
        low_res: &Tensor,
        iou: &[f32],
        choice: MaskChoice,
        obj: f32,
    ) -> Result<FrameResult> {
        let mask = self.frame_mask(low_res)?;
        self.result_with_mask(object, frame_idx, mask, low_res, iou, choice, obj)
    }

    /// The frame's result, its frame-size `mask` already made from `low_res`.
    #[allow(clippy::too_many_arguments)]
    fn result_with_mask(
        &self,
        object: &ObjectTrack,
        frame_idx: usize,
        mask: FrameMask,
        low_res: &Tensor,
        iou: &[f32],
        choice: MaskChoice,
        obj: f32,
    ) -> Result<FrameResult> {
        let (w, h) = self.size;
        let present = obj > self.config.min_obj_score_logits;
        let bbox = if present { mask.bbox() } else { None };
        let size = self.model.config().image_size as f64;
        let (first_frame, prompt_box) = object.first_prompt;
        let output_box = output_box(
            &self.config.output,
            frame_idx == first_frame,
            bbox,
            prompt_box,
        );
        Ok(FrameResult {
            object: object.id,
            frame_idx,
            bbox,
            mask,
            low_res: low_res.clone(),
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
