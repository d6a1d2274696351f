"""`python -m radar2lidar`: what torchrun starts, `torchrun --nproc-per-node N -m radar2lidar`."""

from radar2lidar.cli.main import app

if __name__ == "__main__":  # importing the module (as the import tests do) runs nothing
    app(prog_name="radar2lidar")
