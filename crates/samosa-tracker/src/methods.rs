//! The policies of each method, built from a [`MethodConfig`].

use crate::config::{Method, MethodConfig};
use crate::policy::{
    Dam4SamMemory, MaskPolicy, MemoryPolicy, Sam21, SamosaMask, SamuraiMask, TambMemory,
};
use crate::selection::{build_predictor, MotionGuide};

/// The mask policy of `method`; `large_model`: SAMURAI's default Kalman weight
/// is 0.15 for the large model, 0.25 otherwise.
pub fn mask_policy(
    method: &MethodConfig,
    large_model: bool,
) -> Result<Box<dyn MaskPolicy>, samosa_mp::WeightsError> {
    Ok(match method.method {
        // the mask rule reads no memory sizes
        Method::Sam21 | Method::Dam4Sam => Box::new(Sam21::new(7, 16, None)),
        Method::Samurai => {
            let default_w = if large_model { 0.15 } else { 0.25 };
            let w = method.samurai.kf_score_weight.unwrap_or(default_w);
            Box::new(SamuraiMask::new(&method.samurai, w))
        }
        Method::Samosa => Box::new(samosa_mask(method)?),
    })
}

/// SAMOSA's mask policy with the configured modules: the motion guide runs when
/// MP-guided selection is on or TAMB uses the motion cue.
pub fn samosa_mask(method: &MethodConfig) -> Result<SamosaMask, samosa_mp::WeightsError> {
    let modules = &method.modules;
    let tamb_motion = modules.tamb && method.tamb.use_motion;
    let guide = if modules.mp || tamb_motion {
        Some(MotionGuide::new(build_predictor(&method.mp)?, &method.mp))
    } else {
        None
    };
    let edrm = modules.edrm.then(|| edrm::Edrm::new(method.edrm.clone()));
    Ok(SamosaMask::new(
        method.selection.clone(),
        modules.mp,
        guide,
        edrm,
    ))
}

/// The memory policy of `method`, on SAM 2.1's memory sizes `sam21`.
pub fn memory_policy(method: &MethodConfig, sam21: Sam21) -> Box<dyn MemoryPolicy> {
    match method.method {
        // the frames seen so far bound DAM4SAM's pointers; a known video
        // length (in `sam21.max_obj_ptrs`) is never below them
        Method::Dam4Sam => Box::new(Dam4SamMemory::new(
            method.dam4sam.clone(),
            sam21.num_maskmem,
            sam21.max_obj_ptrs,
        )),
        Method::Sam21 => Box::new(sam21),
        Method::Samurai => Box::new(TambMemory::new(method.samurai.memory.clone(), sam21)),
        Method::Samosa if method.modules.tamb => {
            Box::new(TambMemory::new(method.tamb.clone(), sam21))
        }
        Method::Samosa => Box::new(sam21),
    }
}
