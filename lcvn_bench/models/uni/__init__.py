"""LCVN-Uni: one autoregressive model that predicts the next action and the next observation."""
