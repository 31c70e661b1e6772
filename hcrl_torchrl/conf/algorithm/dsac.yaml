name: dsac
