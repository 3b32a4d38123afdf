"""Local Qwen2.5-VL through transformers: ``Qwen2_5_VLForConditionalGeneration`` + ``AutoProcessor``
+ ``qwen_vl_utils.process_vision_info``; a hub id or any local checkpoint path.

Frames go in as one video (a list of PIL frames) or as several images. Pixels per frame are bounded
(``min_pixels`` / ``max_pixels``: qwen-vl-utils otherwise upscales small frames to at least 128
tokens each). A batch is generated together with left padding. The model loads on first use, so
building the backend (to read its name and model id) costs nothing.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult, parse_output
from lcvn_bench.errors import ConfigError, EnvironmentProblem
from lcvn_bench.optional import require

DEFAULT_MODEL = "Qwen/Qwen2.5-VL-7B-Instruct"
_DTYPES = ("auto", "bfloat16", "float16", "float32")


@dataclass
class QwenBackend:
    model: str = DEFAULT_MODEL  # hub id or local directory
    device: str = "auto"  # "auto" (cuda when available), "cpu", "cuda", "cuda:1", ...
    dtype: str = "auto"  # "auto" (bfloat16 on GPU, float32 on CPU) or a torch dtype name
    frames_as: str = "video"  # "video" (one clip) or "images" (one image per frame)
    min_pixels: int = 4 * 28 * 28  # per frame, after resizing to multiples of 28
    max_pixels: int = 160 * 28 * 28  # 125k px: a 160x120 frame stays at its size (168x112)
    max_new_tokens: int = 512
    retry_temperature: float = 0.7  # after an invalid answer: sample (greedy would repeat it)
    local_files_only: bool = False
    attn_implementation: str | None = None  # e.g. "flash_attention_2" or "sdpa"
    name: str = "qwen"
    _state: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.frames_as not in ("video", "images"):
            raise ConfigError(f"--frames-as {self.frames_as!r}: use video or images")
        if self.dtype not in _DTYPES:
            raise ConfigError(f"--dtype {self.dtype!r}: use one of {', '.join(_DTYPES)}")
        if not 0 < self.min_pixels <= self.max_pixels:
            raise ConfigError("qwen: need 0 < min_pixels <= max_pixels")
        self.model_id = self.model

    def _load(self) -> tuple[Any, Any, Any]:
        if "model" in self._state:
            return self._state["torch"], self._state["model"], self._state["processor"]
        torch: Any = require("torch", extra="annotate", purpose="the qwen backend")
        transformers: Any = require("transformers", extra="annotate", purpose="the qwen backend")
        require("qwen_vl_utils", extra="annotate", purpose="the qwen backend")
        device = self.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if self.dtype == "auto":
            dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
        else:
            dtype = getattr(torch, self.dtype)
        kwargs: dict[str, Any] = {"dtype": dtype, "local_files_only": self.local_files_only}
        if self.attn_implementation:
            kwargs["attn_implementation"] = self.attn_implementation
        try:
            model = transformers.Qwen2_5_VLForConditionalGeneration.from_pretrained(self.model, **kwargs)
            processor = transformers.AutoProcessor.from_pretrained(
                self.model, local_files_only=self.local_files_only
            )
        except OSError as exc:
            raise EnvironmentProblem(
                f"cannot load Qwen2.5-VL from '{self.model}' ({str(exc).splitlines()[0]})",
                hint="pass --model with a local checkpoint directory, or allow Hugging Face Hub downloads",
            ) from exc
        model = model.to(device).eval()
        processor.tokenizer.padding_side = "left"  # batched generation continues from the right end
        self._state.update(torch=torch, model=model, processor=processor, device=device)
        return torch, model, processor

    def _messages(self, req: BackendRequest) -> list[dict[str, Any]]:
        from PIL import Image

        frames = [Image.open(io.BytesIO(b)).convert("RGB") for b in req.frames_jpeg]
        bounds = {"min_pixels": self.min_pixels, "max_pixels": self.max_pixels}
        content: list[dict[str, Any]]
        if not frames:
            content = []
        elif self.frames_as == "video":
            content = [{"type": "video", "video": frames, "sample_fps": req.rate_hz, **bounds}]
        else:
            content = [{"type": "image", "image": f, **bounds} for f in frames]
        content.append({"type": "text", "text": req.prompt})
        return [{"role": "user", "content": content}]

    def prepare_inputs(self, requests: Sequence[BackendRequest]) -> Any:
        """Processor outputs (token ids, pixel values, grids) for a batch, on the model's device."""
        _torch, _model, processor = self._load()
        from qwen_vl_utils import process_vision_info

        conversations = [self._messages(r) for r in requests]
        texts = [
            processor.apply_chat_template(c, tokenize=False, add_generation_prompt=True)
            for c in conversations
        ]
        images, videos, video_kwargs = process_vision_info(conversations, return_video_kwargs=True)
        # The processor resizes again with its own bounds (for video: at least 128 tokens per frame,
        # about 5x the tokens of a 160x120 frame); give it the same bounds as qwen-vl-utils.
        size = {"shortest_edge": self.min_pixels, "longest_edge": self.max_pixels}
        extra: dict[str, Any] = {}
        if images:
            extra["images_kwargs"] = {"size": size}
        if videos:
            extra["videos_kwargs"] = {"size": size}
            # qwen-vl-utils 0.0.14 returns fps as a list, which transformers 5.x rejects: pass a scalar.
            # Frames of one batch come from segments sampled the same way, so one rate fits them all.
            fps = video_kwargs.get("fps") or [2.0]
            extra["fps"] = float(fps[0] if isinstance(fps, list) else fps)
            extra["do_sample_frames"] = False
        inputs = processor(
            text=texts, images=images, videos=videos, padding=True, return_tensors="pt", **extra
        ).to(self._state["device"])
        return inputs

    def _generate(self, requests: Sequence[BackendRequest]) -> list[str]:
        torch, model, processor = self._load()
        inputs = self.prepare_inputs(requests)
        sampling = any(r.attempt > 0 for r in requests)
        gen: dict[str, Any] = {"max_new_tokens": self.max_new_tokens, "do_sample": sampling}
        if sampling:
            gen["temperature"] = self.retry_temperature
            torch.manual_seed(sum(r.attempt for r in requests) * 7919 + len(requests))
        with torch.inference_mode():
            out = model.generate(**inputs, **gen)
        new_tokens = out[:, inputs["input_ids"].shape[1] :]
        return list(processor.batch_decode(new_tokens, skip_special_tokens=True))

    def generate_json(self, requests: Sequence[BackendRequest]) -> list[BackendResult]:
        if not requests:
            return []
        texts = self._generate(requests)
        return [parse_output(t, r.schema) for t, r in zip(texts, requests, strict=True)]
