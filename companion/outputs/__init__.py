"""What a companion run leaves behind: tracks.txt, companion.tlog, annotated video, run summary."""
