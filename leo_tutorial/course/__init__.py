"""Course machinery: one instructor source per lesson -> student versions -> batch grades.

* :mod:`leo_tutorial.course.authoring` -- write ``solutions/NN_name.ipynb`` from Python with
  nbgrader metadata set (``new_notebook``, ``md``, ``code``, ``solution``, ``check``).
* :mod:`leo_tutorial.course.build` -- ``build_students`` (``leo build-students``) and
  ``is_up_to_date``.
* :mod:`leo_tutorial.course.grade` -- ``grade`` / ``main_cli`` (``leo grade``).

See ``book/instructor-guide.md`` for the workflow.
"""
