from os import PathLike
from typing import Callable, List, Optional, Sequence, Tuple, TypeVar, Union

_P = Union[str, PathLike[str]]
_T = TypeVar("_T")
Input = Tuple[str, Optional[str]]

RAY_VERSION: str
MERGED: str

class FolderRun:
    merged: str
    num_shards: int
    computed: List[int]
    skipped: List[int]
    rows: int
    invalid: int
    wall_s: float
    def __init__(
        self, merged: str, num_shards: int, computed: List[int], skipped: List[int], rows: int, invalid: int, wall_s: float
    ) -> None: ...

def list_inputs(paths: Union[_P, Sequence[_P]], *, follow_symlinks: bool = ...) -> List[Input]: ...
def split(items: Sequence[_T], num_shards: int) -> List[List[_T]]: ...
def shard_name(index: int, count: int) -> str: ...
def merge(out_dir: _P, shards: List[List[Input]], *, name: str = ...) -> Tuple[str, int, int]: ...
def score_folder(
    path: Union[_P, Sequence[_P]],
    out_dir: _P,
    *,
    num_shards: int = ...,
    address: Optional[str] = ...,
    threads: int = ...,
    max_retries: int = ...,
    num_cpus: Optional[int] = ...,
    planner: Optional[str] = ...,
    submission: Optional[_P] = ...,
    follow_symlinks: bool = ...,
    timeout_s: Optional[float] = ...,
    _on_shard_start: Optional[Callable[[int], None]] = ...,
) -> FolderRun: ...
