"""The released LCVN folder format: reader, writer and import into this project's tables."""
