"""The shared U-Net, its FFT signature and the losses (paper Sec. 3.2-3.3)."""
