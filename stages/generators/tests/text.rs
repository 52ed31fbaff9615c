//! Checks against tests/data/minilm_reference.json (made by scripts/make_reference.py
//! with the real sentence-transformers pipeline). The model directory comes from
//! `locate_model_dir()`; a missing model is a test FAILURE, not a skip.

use std::sync::OnceLock;

use hoiprior_generators::text::{DIM, MAX_TOKENS, TextEncoder, locate_model_dir};
use serde_json::Value;

fn encoder() -> &'static TextEncoder {
    static ENC: OnceLock<TextEncoder> = OnceLock::new();
    ENC.get_or_init(|| {
        let dir = locate_model_dir().unwrap_or_else(|e| panic!("model not found: {e}"));
        TextEncoder::load(&dir).unwrap_or_else(|e| panic!("cannot load model: {e}"))
    })
}

fn reference() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/minilm_reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect(path)).expect("reference json")
}

fn ids_of(v: &Value) -> Vec<u32> {
    v["ids"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect()
}

fn cosine(a: &[f32], b: &[f32]) -> f32 {
    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    dot / (a.iter().map(|x| x * x).sum::<f32>().sqrt() * b.iter().map(|x| x * x).sum::<f32>().sqrt())
}

#[test]
fn token_ids_match_reference() {
    let r = reference();
    let cases = r["sentences"].as_array().unwrap().iter().chain(r["tokenizer_only"].as_array().unwrap());
    for case in cases {
        let text = case["text"].as_str().unwrap();
        let got = encoder().tokenize(text);
        assert_eq!(got, ids_of(case), "token ids differ for {text:?}");
        assert!(got.len() <= MAX_TOKENS);
    }
}

#[test]
fn embeddings_match_reference() {
    let r = reference();
    let sentences = r["sentences"].as_array().unwrap();
    let texts: Vec<&str> = sentences.iter().map(|s| s["text"].as_str().unwrap()).collect();
    let batch = encoder().embed_batch(&texts);
    for (case, got) in sentences.iter().zip(&batch) {
        let want: Vec<f32> = case["embedding"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
        assert_eq!(got.len(), DIM);
        assert_eq!(want.len(), DIM);
        let cos = cosine(got, &want);
        let max_diff = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        let norm = got.iter().map(|x| x * x).sum::<f32>().sqrt();
        println!("{:?}: cosine {cos:.8}, max |diff| {max_diff:.2e}", case["text"].as_str().unwrap());
        assert!(cos >= 0.9999, "cosine {cos} for {:?}", case["text"]);
        assert!(max_diff <= 1e-4, "max abs diff {max_diff} for {:?}", case["text"]);
        assert!((norm - 1.0).abs() < 1e-5, "norm {norm}");
        assert_eq!(got, &encoder().embed(case["text"].as_str().unwrap()), "embed_batch != embed");
    }
}

#[test]
fn similar_sentences_are_closer() {
    let e = encoder();
    let mug = e.embed("pick up the mug by its handle");
    let cup = e.embed("grab the cup by the handle");
    let can = e.embed("pick up the can and hold it");
    let far = e.embed("the stock market fell sharply on tuesday");
    let weather = e.embed("it will rain in the mountains tomorrow");
    assert!(cosine(&mug, &cup) > cosine(&mug, &far), "mug~cup should beat mug~stocks");
    assert!(cosine(&mug, &can) > cosine(&mug, &weather), "mug~can should beat mug~weather");
    assert!(cosine(&mug, &cup) > 0.5 && cosine(&mug, &far) < 0.3);
}

#[test]
fn missing_model_dir_errors_name_the_path() {
    let err = TextEncoder::load(std::path::Path::new("/nonexistent/minilm")).unwrap_err();
    assert!(err.to_string().starts_with("/nonexistent/minilm/vocab.txt"), "{err}");
}

#[test]
fn wrong_tensor_shape_is_reported_by_name() {
    use safetensors::tensor::{Dtype, TensorView};
    let src = locate_model_dir().unwrap_or_else(|e| panic!("model not found: {e}"));
    let dir = std::env::temp_dir().join(format!("minilm-badshape-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(src.join("vocab.txt"), dir.join("vocab.txt")).unwrap();
    let data = vec![0u8; 10 * DIM * 4];
    let view = TensorView::new(Dtype::F32, vec![10, DIM], &data).unwrap();
    let bytes = safetensors::serialize([("embeddings.word_embeddings.weight", view)], None).unwrap();
    std::fs::write(dir.join("model.safetensors"), bytes).unwrap();
    let err = TextEncoder::load(&dir).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).ok();
    assert!(err.starts_with(dir.join("model.safetensors").to_str().unwrap()), "{err}");
    assert!(err.contains("embeddings.word_embeddings.weight") && err.contains("[10, 384]"), "{err}");
}
