from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
