# Conda environment with the same dependencies as pyproject.toml (for conda users).
# The Makefile does not need it: `make demo` / `make test` build .venv with pip.
#   conda env create -f environment.yml && conda activate ablation-toolkit && pip install -e '.[test]' --no-deps
name: ablation-toolkit
channels:
  - conda-forge
dependencies:
  - python=3.11
  - numpy>=1.26
  - scipy>=1.11
  - shapely>=2.0
  - scikit-image>=0.22
  - pandas>=2.0
  - matplotlib>=3.7
  - jupyterlab>=4.0
  - ipywidgets>=8.0
  - ipykernel>=6.29
  - pytest>=8.0
  - hypothesis>=6.100
  - libusb          # open3d needs libusb-1.0 at import
  - pip
  - pip:
      - opencv-python-headless>=4.8
      - open3d>=0.18
      - pybullet>=3.2.5
      - meshcat>=0.3.2
      - nbval>=0.11
