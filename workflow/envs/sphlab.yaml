# Environment for `snakemake --use-conda` (optional; the default is the current Python).
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - pip:
      - -e ../..
