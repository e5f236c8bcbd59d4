"""The chain itself: configuration, errors, artifacts and manifests, stages, the papermill
runner and the Ray sweep."""
