"""The project's experiments: train and study configs (``experiments.configs``), the analysis
tools users run on finished runs (``python -m experiments.analysis NAME``), one-off checks
(``experiments/checks``), benchmarks (``experiments/benchmarks``) and the results book
(``experiments/RESULTS.md``)."""
