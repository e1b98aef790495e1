"""One evaluation for every policy: seeded rollouts, scores, and the comparison table."""

from planners.evaluation.compare import compare_methods, markdown_table, write_comparison
from planners.evaluation.rollout import (
    EvaluationConfig,
    Rollout,
    evaluate_policy,
    rollout,
    write_evaluation,
)

__all__ = ["EvaluationConfig", "Rollout", "compare_methods", "evaluate_policy",
           "markdown_table", "rollout", "write_comparison", "write_evaluation"]
