# Sourced by the scripts: where the ONNX Runtime library of the venv lives.
ORT_LIB=$(ls "$(pwd)"/.venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1* 2>/dev/null | head -n 1 || true)
export ORT_DYLIB_PATH="${ORT_DYLIB_PATH:-$ORT_LIB}"
