"""Analysis of finished runs: loading their files, the comparison's metrics, figures and reports."""
