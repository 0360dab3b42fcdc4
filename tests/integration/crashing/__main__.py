raise RuntimeError("this service always crashes")
