"""The shipped LCD models (``NAME.npz`` weights + ``NAME.json`` training metadata), installed as the package
data ``serow_lcd.models`` (pyproject.toml maps this folder there) and found with ``importlib.resources``."""
