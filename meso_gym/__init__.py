"""meso_gym: meso-scale peg-in-hole pushing under uncertainty."""
