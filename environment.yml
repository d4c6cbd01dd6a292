# Conda environment with the same dependencies as pyproject.toml (for conda users);
# tests/test_setup.py checks that the two name the same packages with the same bounds.
# The Makefile does not need it: `make demo` / `make test` build .venv with pip.
#   conda env create -f environment.yml && conda activate ablation-toolkit && pip install -e . --no-deps
name: ablation-toolkit
channels:
  - conda-forge
dependencies:
  - python=3.11
  - libusb          # open3d needs libusb-1.0 at import
  - pip
  # the package's own dependencies ([project] dependencies)
  - numpy>=1.26
  - scipy>=1.11
  - shapely>=2.0
  - scikit-image>=0.22
  - pandas>=2.0
  - matplotlib>=3.10
  - jupyterlab>=4.0
  - ipywidgets>=8.0
  - ipykernel>=6.29,<7
  - numba>=0.59
  - tqdm>=4.66
  - dask>=2024.1
  - distributed>=2024.1
  - pyarrow>=14
  - threadpoolctl>=3.1
  # the test extra ([project.optional-dependencies] test)
  - pytest>=8.0
  - hypothesis>=6.100
  - nbval>=0.11
  - import-linter>=2.16
  - mkdocs>=1.6
  - mkdocs-material>=9.5
  - mkdocstrings[python]>=0.26
  - mdx-truly-sane-lists>=1.3
  - pip:
      # not on conda-forge, or only as other builds than the wheels the figures were measured with
      - opencv-python-headless>=4.8
      - open3d>=0.18
      - pybullet>=3.2.5
      - meshcat>=0.3.2
      - clipper2-py>=0.1.1,<0.2
      - jupyter-ui-poll>=1.0
      - py_trees>=2.2
      - playwright>=1.40
