# pre-commit hooks of idapbc (https://pre-commit.com). Use them from a design repository with
#
#   repos:
#     - repo: <the URL of this repository>
#       rev: <a tag or commit>
#       hooks:
#         - id: idapbc-validate
#
# and override `files:` there when the system files live elsewhere than systems/.
- id: idapbc-validate
  name: idapbc validate
  description: Model checks (dimensions, symmetry, positive definiteness, rank, PDE residuals) on the changed system files.
  entry: idapbc validate
  language: python
  files: ^systems/.*\.ya?ml$
  types: [yaml]
- id: idapbc-check
  name: idapbc check
  description: The full analysis and verdict of the changed system files; fails on a fail or inconclusive verdict.
  entry: idapbc check
  language: python
  files: ^systems/.*\.ya?ml$
  types: [yaml]
