road:
	lanes: 3
