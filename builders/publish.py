"""``egotraj publish DATASET --repo org/egotraj``: create the Hub dataset repo and upload the folder.

Uses ``HfApi.create_repo`` and ``HfApi.upload_folder`` (resumable, multi-commit in huggingface-hub 2).
The token comes from ``HF_TOKEN`` / the Hub login, the endpoint from ``HF_ENDPOINT`` or ``--endpoint``.
"""

from __future__ import annotations

from pathlib import Path

ALLOW = ["README.md", "data/*.tar", "trajectories/*.parquet", "stats.json", "manifest.json", "plots/*.png"]


def publish(dataset: str | Path, repo_id: str, *, private: bool = False, endpoint: str | None = None,
            token: str | None = None, commit_message: str = "Upload EgoTraj") -> str:
    """Verify ``dataset`` (manifest, checksums, card) and upload it to the Hub dataset ``repo_id``; returns its URL."""
    from huggingface_hub import HfApi

    from egotraj_data.loading import verify

    root = Path(dataset)
    if not (root / "README.md").exists() or not (root / "manifest.json").exists():
        raise FileNotFoundError(f"{root}: not a built dataset (README.md and manifest.json are missing)")
    verify(root)
    api = HfApi(endpoint=endpoint, token=token)
    url = api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
    api.upload_folder(repo_id=repo_id, repo_type="dataset", folder_path=str(root), allow_patterns=ALLOW,
                      commit_message=commit_message)
    return str(url)
