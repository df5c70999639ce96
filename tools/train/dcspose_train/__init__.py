"""dcspose_train: training, ONNX export and INT8 quantisation of the DCSPose extractor.

See docs/training.md (data format, CLI, model I/O) and docs/preprocessing.md (the crop rule).

# Layout
- `preprocess`: the crop-and-normalise rule (numpy twin of vision/src/preprocess.rs).
- `golden`: writes the golden vectors both implementations are tested against.
- `models`: the `paper`, `edge`, `1ch` and `rgb` extractors.
- `similarity`: masked local cosine similarity, InfoNCE.
- `data`: the training-pair folder format reader, and a tiny procedural generator.
- `augment`: RGB query augmentations.
- `config`: TOML training config with validation.
- `train`: the training loop (checkpoints, resume, log).
- `onnx_tools`: export, quantisation, comparison, benchmarks.
- `cli`: `python -m dcspose_train ...`.
"""
