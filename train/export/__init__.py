"""``dob export``: a learned agent as an ONNX model (:mod:`~train.export.onnx_model`)."""

__all__: list[str] = []
