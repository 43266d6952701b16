"""Tuned gains per controller kind (hil tune -o): config layers, shipped with the package; hil compare applies them."""
