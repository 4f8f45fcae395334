"""Course machinery: one instructor source per lesson -> student versions -> batch grades.

* :mod:`leo_tutorial.course.authoring` -- write ``solutions/NN_name.ipynb`` from Python with
  nbgrader metadata set (``new_notebook``, ``md``, ``code``, ``solution``, ``check``).
* :mod:`leo_tutorial.course.build` -- ``build_students`` (``leo build-students``) and
  ``is_up_to_date``.
* :mod:`leo_tutorial.course.grade` -- ``grade`` (``leo grade``, whose arguments live in
  :mod:`leo_tutorial.cli.course`), the batch; its steps: :mod:`~leo_tutorial.course.submissions`
  (which files are graded), :mod:`~leo_tutorial.course.reading` (the grader's bounded reading
  of a file), :mod:`~leo_tutorial.course.execute` (the run in the sandboxed kernel,
  :mod:`~leo_tutorial.course.sandbox`), :mod:`~leo_tutorial.course.score` (exercises, judges'
  probes, points; :mod:`~leo_tutorial.course.judge`, :mod:`~leo_tutorial.course.twins`,
  :mod:`~leo_tutorial.course.agent_grade`) and :mod:`~leo_tutorial.course.report` (the CSV, the
  JSON report, the feedback notebooks).

See ``book/instructor-guide.md`` for the workflow.
"""
