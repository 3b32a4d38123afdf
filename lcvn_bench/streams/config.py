"""``IngestConfig``: every parameter of the ingestion steps, frozen and recorded with each part file."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from lcvn_bench.errors import ConfigError
from lcvn_bench.hashing import sha256_json

GEOMETRIES = ("crop", "squeeze")
DUPLICATE_POLICIES = ("keep", "drop")
FINGERPRINTS = ("stat", "sha256")
SAMPLING_RULES = ("grid", "reference")
STAMP_MODES = ("record", "header", "auto")  # lcvn_bench.streams.stamps


@dataclass(frozen=True)
class IngestConfig:
    """Parameters of sampling, image handling and filtering. Defaults follow docs/ingestion.md."""

    # Sampling (bags): fixed grid on record time from the bag-wide start, latest-before association.
    rate_hz: float = 4.0
    # "grid": t_k = start + k / rate (exact steps). "reference": visualnav-transformer's rule, a
    # sample at the first message at least 1/rate after the previous sample (process_data_utils.py,
    # get_images_and_odom), so reference mode matches its frames one for one.
    sampling: str = "grid"
    # Header stamps: "record" (ignored), "header" (every new message's stamp must advance, else the
    # step is cut), "auto" (as "header", but a topic whose stamps are frozen or far from record time
    # is reported and left on record time). See lcvn_bench/streams/stamps.py.
    stamps: str = "auto"
    # A sample whose image or pose message is older than this is a time gap (the trajectory is cut).
    max_stale_s: float = 0.5
    # A message whose header stamp and record time disagree by more than this beyond its topic's
    # median offset is dropped as clock_skew (stamps "header" / "auto"; 0 = no check).
    max_clock_skew_s: float = 1.0
    # A step faster than this (m/s) is cut as speed_jump; 0 = each source's own maximum
    # (sources/specs.py max_speed_mps; a custom bag's [source] max_speed_mps).
    max_speed_mps: float = 0.0
    # "keep": a frame repeated because the camera is slower than rate_hz stays (reference; counted in
    # Trajectory.duplicate_frames). "drop": such samples are removed before filtering.
    duplicates: str = "keep"
    # Frames: centre crop to the output aspect, then resize (INTER_AREA), then JPEG at this quality.
    width: int = 160
    height: int = 120
    jpeg_quality: int = 90
    # Decode JPEGs at 1/2, 1/4 or 1/8 size when the output still fits (cv2.IMREAD_REDUCED_COLOR_*).
    reduced_decode: bool = True
    # TartanDrive's 2:1 frames: "crop" (faithful geometry, default) or "squeeze" (reference: resize
    # the whole frame to the output size, distorting it).
    tartan_geometry: str = "crop"
    # Backward-motion filter: a step is forward when its forward component is >= min_forward_m.
    backward_filter: bool = True
    min_forward_m: float = 1e-5  # reference threshold; with it a stationary step cuts, as in the reference
    # Steps shorter than this (metres) are reported as "stationary" rather than "backwards".
    stationary_m: float = 1e-3
    # Keep the last frame of a segment (the pose reached by its last forward step). False = reference
    # (filter_backwards), which also loses the last two frames of a segment that runs to the end.
    keep_last_frame: bool = True
    # Minimum segment length in steps (transitions between frames): the paper drops "shorter than
    # three steps", so a kept segment has at least min_steps + 1 frames.
    min_steps: int = 3
    # ReCon: the reference applies no backward filter; the LCVN paper says it applies one.
    recon_backward_filter: bool = True
    # How a raw file is fingerprinted for resumability: "stat" (size + mtime) or "sha256" (content).
    fingerprint: str = "stat"

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError(f"rate_hz must be positive (got {self.rate_hz})")
        if self.width < 8 or self.height < 8:
            raise ConfigError(f"output size {self.width}x{self.height} is too small (at least 8x8)")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"jpeg_quality must be in 1..100 (got {self.jpeg_quality})")
        if self.tartan_geometry not in GEOMETRIES:
            raise ConfigError(f"tartan_geometry must be one of {GEOMETRIES} (got {self.tartan_geometry!r})")
        if self.duplicates not in DUPLICATE_POLICIES:
            raise ConfigError(f"duplicates must be one of {DUPLICATE_POLICIES} (got {self.duplicates!r})")
        if self.sampling not in SAMPLING_RULES:
            raise ConfigError(f"sampling must be one of {SAMPLING_RULES} (got {self.sampling!r})")
        if self.stamps not in STAMP_MODES:
            raise ConfigError(f"stamps must be one of {STAMP_MODES} (got {self.stamps!r})")
        if self.fingerprint not in FINGERPRINTS:
            raise ConfigError(f"fingerprint must be one of {FINGERPRINTS} (got {self.fingerprint!r})")
        if self.min_steps < 0 or self.max_stale_s <= 0:
            raise ConfigError("min_steps must be >= 0 and max_stale_s > 0")
        if not (self.max_clock_skew_s >= 0 and self.max_speed_mps >= 0):
            raise ConfigError(
                "max_clock_skew_s and max_speed_mps must be >= 0 (0 = no check / the source's own)"
            )

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def digest(self) -> str:
        """Hash of everything that changes the output (not the fingerprint method)."""
        d = self.to_dict()
        d.pop("fingerprint")
        return sha256_json(d)

    @classmethod
    def from_dict(cls, data: dict[str, Any], base: IngestConfig | None = None) -> IngestConfig:
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(
                f"unknown ingest option(s) {', '.join(unknown)}", hint=f"known: {', '.join(sorted(known))}"
            )
        try:
            return replace(base or cls(), **data)
        except TypeError as exc:
            raise ConfigError(f"invalid ingest options: {exc}") from exc


def parse_size(text: str) -> tuple[int, int]:
    """'160x120' -> (160, 120)."""
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise ConfigError(f"size '{text}' is not WIDTHxHEIGHT, e.g. 160x120") from None
