"""Sets of true plants for robustness studies (hil sweep --plants, hil compare --plants): data, shipped with the package."""
