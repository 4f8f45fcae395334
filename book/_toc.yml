# The book's pages. Lessons are globbed, so a lesson added with
# `bash scripts/execute_solutions.sh` appears without editing this file.
# results, measurements and sweeps are rendered from book/pages/ by book/render_pages.py (committed);
# _generated/all-results is written at each build by make_results_page.py (git-ignored).
format: jb-book
root: intro
parts:
  - caption: Start here
    chapters:
      - file: setup
  - caption: Lessons
    chapters:
      - glob: lessons/*
  - caption: Results
    chapters:
      - file: results
      - file: measurements
      - file: sweeps
  - caption: Teaching and reference
    chapters:
      - file: instructor-guide
      - file: glossary
      - file: _generated/all-results
