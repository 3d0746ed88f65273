# M helpers cannot exceed N volunteers
cp:
  volunteers: 3
  select: 5
