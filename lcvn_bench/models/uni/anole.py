"""The full preset: Anole-7B through transformers' Chameleon classes, with LoRA through peft.

- ``AnoleForGeneration`` is ``transformers.ChameleonForConditionalGeneration`` with one change: its
  ``forward`` returns the image-token logits as computed. Upstream sets them to the dtype's minimum
  ("Disallow image tokens"), so the stock class can never emit an image token; the release gets
  around it with a vendored fork (``lcvnuni/custom_chameleon.py``).
- ``LORA_PRESETS``: ``"release"`` is ``scripts/load_model.py``'s ``LoraConfig(r=8, lora_alpha=16,
  q/k/v/o_proj, lora_dropout=0.1, bias="none", modules_to_save=["lm_head"])`` (the whole head is
  trained, ~0.27 B parameters); ``"paper"`` is the paper's "rank 16 on the qkv projections", with only
  the adapters trained (alpha 32 and dropout 0.1 are not given by the paper: the release's ratio).
- ``load_anole`` loads the weights (default ``leloy/Anole-7b-v0.1-hf``, as the release), adds the
  1,554 action bin tokens to the tokenizer and the embeddings, sets the processor to 448 px (784
  image tokens; 400 px gives 625), and applies a LoRA preset. It needs the weights (about 14 GB in
  bf16) and, in practice, a GPU.
"""

from __future__ import annotations

from typing import Any

from lcvn_bench.errors import ConfigError
from lcvn_bench.optional import require

ANOLE_ID = "leloy/Anole-7b-v0.1-hf"

LORA_PRESETS: dict[str, dict[str, Any]] = {
    "release": {
        "r": 8,
        "lora_alpha": 16,
        "target_modules": ["q_proj", "k_proj", "v_proj", "o_proj"],
        "lora_dropout": 0.1,
        "bias": "none",
        "modules_to_save": ["lm_head"],
    },
    "paper": {
        "r": 16,
        "lora_alpha": 32,
        "target_modules": ["q_proj", "k_proj", "v_proj"],
        "lora_dropout": 0.1,
        "bias": "none",
    },
}


def lora_config(preset: str) -> Any:
    """The ``peft.LoraConfig`` of a named preset ("release" or "paper")."""
    peft = require("peft", extra="models", purpose="LoRA for LCVN-Uni")
    if preset not in LORA_PRESETS:
        raise ConfigError(f"unknown LoRA preset {preset!r}", hint=f"choose one of {', '.join(LORA_PRESETS)}")
    return peft.LoraConfig(**LORA_PRESETS[preset])


def apply_lora(model: Any, preset: str) -> Any:
    """``peft.get_peft_model(model, lora_config(preset))``: only the preset's parts stay trainable."""
    peft = require("peft", extra="models", purpose="LoRA for LCVN-Uni")
    return peft.get_peft_model(model, lora_config(preset))


def trainable_parameters(model: Any) -> int:
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


_CLASS: Any = None


def anole_class() -> Any:
    """``AnoleForGeneration``: the Chameleon generation class with image logits left unmasked."""
    global _CLASS
    if _CLASS is not None:
        return _CLASS
    tf = require("transformers", extra="models", purpose="the Anole-7B preset of LCVN-Uni")
    from transformers.modeling_outputs import CausalLMOutputWithPast

    class AnoleForGeneration(tf.ChameleonForConditionalGeneration):  # type: ignore[name-defined]
        """``ChameleonForConditionalGeneration`` whose image-token logits are not masked."""

        def forward(
            self,
            input_ids: Any = None,
            pixel_values: Any = None,
            attention_mask: Any = None,
            position_ids: Any = None,
            cache: Any = None,
            inputs_embeds: Any = None,
            labels: Any = None,
            use_cache: Any = None,
            logits_to_keep: int = 0,
            **kwargs: Any,
        ) -> Any:
            if "past_key_values" in kwargs:  # the name transformers' generate() may still pass
                cache = kwargs.pop("past_key_values")
            outputs = self.model(
                input_ids=input_ids,
                pixel_values=pixel_values,
                attention_mask=attention_mask,
                position_ids=position_ids,
                cache=cache,
                inputs_embeds=inputs_embeds,
                use_cache=use_cache,
                **kwargs,
            )
            hidden = outputs[0]
            if isinstance(logits_to_keep, int) and logits_to_keep > 0:
                hidden = hidden[:, -logits_to_keep:]
            logits = self.lm_head(hidden)  # no image-token masking: Uni must generate images
            loss = None
            if labels is not None:
                loss = self.loss_function(logits=logits, labels=labels, vocab_size=self.config.vocab_size)
            return CausalLMOutputWithPast(
                loss=loss,
                logits=logits,
                cache=outputs.cache,
                hidden_states=outputs.hidden_states,
                attentions=outputs.attentions,
            )

    _CLASS = AnoleForGeneration
    return _CLASS


def image_token_ids(model: Any) -> list[int]:
    """The BPE ids of the image codes (``vocabulary_mapping.image_tokens``), ascending."""
    return list(model.model.vocabulary_mapping.image_tokens)


def load_anole(
    model_id: str = ANOLE_ID,
    *,
    lora: str | None = "release",
    image_size: int = 448,
    dtype: str = "bfloat16",
    device_map: str | None = None,
    with_processor: bool = True,
    **from_pretrained: Any,
) -> dict[str, Any]:
    """Load Anole through transformers, add the bin tokens, apply a LoRA preset.

    Returns ``{"model", "processor", "vq", "bin_token_ids"}`` (processor None when not asked for).
    """
    torch = require("torch", extra="models")
    tf = require("transformers", extra="models")
    from lcvn_bench.models.uni.action_tokens import ActionBinTokenizer
    from lcvn_bench.models.uni.vq import ChameleonVQ

    cls = anole_class()
    model = cls.from_pretrained(
        model_id, dtype=getattr(torch, dtype), device_map=device_map, **from_pretrained
    )
    vq = ChameleonVQ(model.model.vqmodel, image_size=image_size)
    bins = ActionBinTokenizer().vocabulary
    processor = None
    bin_ids: list[int] = []
    if with_processor:
        processor = tf.AutoProcessor.from_pretrained(model_id, image_seq_length=vq.tokens_per_frame)
        processor.tokenizer.add_tokens(bins, special_tokens=True)
        processor.tokenizer.padding_side = "left"
        processor.image_processor.size = {"shortest_edge": image_size}
        processor.image_processor.crop_size = {"height": image_size, "width": image_size}
        if model.get_input_embeddings().weight.shape[0] != len(processor.tokenizer):
            model.resize_token_embeddings(len(processor.tokenizer))
        model.config.pad_token_id = processor.tokenizer.pad_token_id
        bin_ids = list(processor.tokenizer.convert_tokens_to_ids(bins))
    if lora is not None:
        model = apply_lora(model, lora)
    return {"model": model, "processor": processor, "vq": vq, "bin_token_ids": bin_ids}
