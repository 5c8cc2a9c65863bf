"""The one exception type meshmark raises for bad input.

Every problem a user can cause (a missing file, a corrupt mesh, a payload of the wrong length …) is a
:class:`MeshmarkError` whose message is one line naming the problem; the CLI prints it and exits 2.
"""


class MeshmarkError(ValueError):
    """Bad input: the message is a single line that names the problem."""


class MeshmarkNote(UserWarning):
    """Something the user should know that is not an error (a glTF primitive that is not triangles
    and was left alone, say): the library warns with it, the CLI prints it as one line
    ``meshmark: note: …`` on stderr (not with --quiet)."""
