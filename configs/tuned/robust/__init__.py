"""Robustly tuned gains per controller kind (hil tune KIND --plants FILE -o): config layers, shipped with the package; hil compare --gains robust applies them."""
