"""`python -m radar2lidar`: what torchrun starts, `torchrun --nproc-per-node N -m radar2lidar`."""

from radar2lidar.cli.main import app

app(prog_name="radar2lidar")
