"""Reference models of the LCVN paper, trainable and runnable from ``lcvn-bench``.

Layout (nouns at the bottom, stages on top):

- ``common/``: parts every model shares: the noise schedule and diffusion helpers, embeddings
  (timestep, RoPE-3D, action encoders), text encoders and latent codecs, each behind one interface;
- ``data.py``: training windows (frames, [dx, dy, dyaw, dt] actions, instructions) from an exported dataset;
- ``training.py``: the one training loop (AdamW, warmup + cosine, grad clip, EMA, exact resume);
- ``checkpoint.py``: safetensors + config JSON through huggingface_hub's ``PyTorchModelHubMixin``;
- ``registry.py``: named models (``lcvn-wm``, ...) and ``package.module:Class`` predictors;
- one sub-package per model family (``wm/``, ...), each declaring its ``MODEL`` entry in ``__init__``.

Torch is imported by the modules below, never by this package's ``__init__`` (``--help`` stays light).
"""
