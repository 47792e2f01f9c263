//! Motion-predictor weights with a NaN, an infinity or an absurd value are
//! refused on load, naming the file and the tensor (they used to load and
//! make every predicted box 0,0,0,0).

use std::collections::BTreeMap;
use std::io::Write;

use candle_core::{Device, Tensor};
use samosa_mp::{load_safetensors_bytes, load_weights, save_safetensors, shipped, WeightsError};

#[test]
fn nan_inf_and_huge_weights_are_refused() {
    let good =
        load_safetensors_bytes(shipped::LSTM, std::path::Path::new(shipped::LSTM_FILE)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let tensors = safetensors::SafeTensors::deserialize(shipped::LSTM).unwrap();
    let mut names: Vec<String> = tensors.names().into_iter().map(str::to_string).collect();
    names.sort();
    let victim = names[names.len() / 2].clone();
    for (tag, bad) in [("nan", f32::NAN), ("inf", f32::INFINITY), ("huge", 1e38)] {
        let mut map = BTreeMap::new();
        for n in &names {
            let view = tensors.tensor(n).unwrap();
            let mut values: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect();
            if *n == victim {
                values[3] = bad;
            }
            let t = Tensor::from_vec(values, view.shape(), &Device::Cpu).unwrap();
            map.insert(n.clone(), t);
        }
        let path = dir.path().join(format!("{tag}.safetensors"));
        save_safetensors(&path, &good.config, &map, &BTreeMap::new()).unwrap();
        let err = load_weights(&path).unwrap_err();
        assert!(matches!(err, WeightsError::Values { .. }), "{tag}: {err:?}");
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("{tag}.safetensors"))
                && msg.contains(&victim)
                && msg.contains("element 3"),
            "{msg}"
        );
    }
    // the shipped files load
    let path = dir.path().join("good.safetensors");
    std::fs::File::create(&path)
        .unwrap()
        .write_all(shipped::LSTM)
        .unwrap();
    load_weights(&path).unwrap();
}
