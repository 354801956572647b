"""Coursework cut from the PER fences: student copies of the PER scripts and a grader.

    python -m coursework make --out DIR [--sumtree] [--force]
    python -m coursework grade FILE [FILE ...]

`parts` finds the parts (the fences that hold code to write, and with --sumtree the sum tree's
loops), writes their stubs and puts one part of a student's file into the reference script.
`grade` runs the project's own tests on those hybrids, one part at a time. README.md in this
folder is the exercise sheet.
"""
