"""Source datasets: declarative facts (``specs``) and one reader module per source."""
