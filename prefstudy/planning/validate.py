"""Independent plan validation with unified-planning's validator on the classical problem."""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..core.errors import PlanningError

Action = tuple[str, tuple[str, ...]]


class UPValidator:
    """Parses a classical domain and problem once, then validates plans against them."""

    def __init__(self, domain: str, problem: str, label: str = "problem") -> None:
        import unified_planning.shortcuts as up_shortcuts
        from unified_planning.io import PDDLReader

        up_shortcuts.get_environment().credits_stream = None
        self.label = label
        self._reader = PDDLReader()
        with tempfile.TemporaryDirectory(prefix="prefstudy-up-") as tmp:
            (Path(tmp) / "domain.pddl").write_text(domain)
            (Path(tmp) / "problem.pddl").write_text(problem)
            try:
                self.problem = self._reader.parse_problem(str(Path(tmp) / "domain.pddl"), str(Path(tmp) / "problem.pddl"))
            except Exception as error:  # UP raises several exception types for bad PDDL
                raise PlanningError(f"{label}: unified-planning cannot parse the PDDL ({type(error).__name__}: {error})") from None
        self._validator = up_shortcuts.PlanValidator(problem_kind=self.problem.kind)

    def validate(self, plan: tuple[Action, ...], plan_label: str = "plan") -> None:
        """Raise :class:`PlanningError` naming the plan and UP's reason when it is invalid."""
        text = "\n".join(f"({name} {' '.join(args)})" for name, args in plan)
        try:
            up_plan = self._reader.parse_plan_string(self.problem, text)
        except Exception as error:
            raise PlanningError(f"{self.label}, {plan_label}: plan does not parse ({error})") from None
        result = self._validator.validate(self.problem, up_plan)
        if result.status.name != "VALID":
            reason = getattr(result, "reason", None) or getattr(result, "log_messages", "")
            raise PlanningError(f"{self.label}, {plan_label}: invalid by unified-planning ({reason})")
