# Jupyter Book 1.x configuration of the course book: `jupyter-book build book/`.
# It renders; it never runs notebooks. The lessons in book/lessons/ were executed beforehand
# by `bash scripts/execute_solutions.sh` (quick mode), so the build needs no kernel and no network.
title: "LEO tutorial: building from expert observations"
author: the leo-tutorial authors
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints"]

execute:
  execute_notebooks: "off"

parse:
  myst_enable_extensions: [colon_fence, dollarmath, deflist]

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  home_page_in_navbar: true

sphinx:
  # Writes the appendix of every result file into the git-ignored _generated/ before every build
  # (make_results_page.py); the other pages are committed (render_pages.py), so a build leaves the
  # checkout clean.
  local_extensions:
    make_results_page: ./
  config:
    # The lessons are committed with outputs; a heading level jump in a notebook's markdown
    # is not worth a warning.
    suppress_warnings: ["myst.header"]
