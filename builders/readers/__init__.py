"""Raw-dataset readers: each turns a release's files into clip tasks and clips (see ``common``)."""
